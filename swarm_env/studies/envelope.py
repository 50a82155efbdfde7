"""Operational envelope of the saturated allocation (Section II.C, eqs. 34-40).

How small may the symmetric actuator bound U (``|u_k| <= U``, N) be before the
constrained allocation (33) becomes infeasible in steady state, as a function of
the operating point (T, J)? For every point of a grid over 5 <= T <= 20,
5 <= J <= 20 the swarm regulates T and J (center held at the origin, constant
references) from one fixed initial condition, and the steady-state threshold is
measured two ways:

exact
    The closed loop runs with the unconstrained pseudo-inverse allocation (32), so
    its trajectory does not depend on U. At each steady-window step the smallest
    bound that admits ``B u = nu`` is the LP value
    :func:`~swarm_env.allocation.min_feasible_bound`; the threshold is its maximum
    over the window. Pruned, not approximated: any ``u`` with ``B u = nu`` bounds
    the LP value by ``max|u|`` (the pinv answer, or a nearby step's LP minimiser
    moved onto this step's constraint), so steps are visited by decreasing bound
    and the LP stops once the bound falls to the running maximum; a 3.6 s window
    (1440 steps) then needs a handful of LPs beyond the every-4th-step samples
    taken for the quantiles.
experimental
    As the paper did: bisection on U, each trial a closed-loop run with the bounded
    QP allocation (``allocation="qp", bounds=U``), U feasible when no steady-window
    step has ``not rec.allocation.feasible``. The transient is excluded as in the
    paper (it bounds only the steady phase): a trial starts from the pinv run's
    state at the start of the window, which is the same as a full QP run with
    ``BoundSchedule(transient=inf, steady=U, switch_time=window start)`` (with an
    inactive bound the QP returns the pinv solution itself). The bracket needs no
    trial: below the LP value at the first window step the first step is
    infeasible, and at ``U = max|u_pinv|`` over the window the QP reproduces the
    pinv run, which is feasible.

The two differ because with an active bound the QP answer is not the pinv answer:
T, J and the center follow the same sliding dynamics (both realise ``B u = nu``),
but the members' individual paths differ and, the member motion being chaotic,
soon meet different close encounters; the threshold is set by those encounters
(see ``docs/envelope.md``). Both are reported per point, with their difference.

The fits are least squares for (37), ``u_sat_min ~ c0 + c1 T + c2 J``, and its
conservative version (c0 raised until every computed point lies on or below the
plane), and for the tracking case (40) ``c0 + c1 T + c2 J + c3 T' + c4 J''`` over
per-step samples of sinusoidal references. Grids run through
:func:`swarm_env.studies.sweep.run_sweep` (parallel, resumable, optionally on Ray).

Units: T is kinetic energy per member (J with the default 1 kg members), J is
``1/2 sum alpha_i |x_i - xbar|^2`` (m^2 with alpha = 1), bounds are forces (N).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.distance import pdist

from swarm_env.allocation import min_feasible_allocation
from swarm_env.core.model import SwarmModel
from swarm_env.core.params import ControllerGains, SwarmParams
from swarm_env.core.references import Constant, Reference, Sinusoid
from swarm_env.core.simulation import SwarmSimulation, initial_state
from swarm_env.core.sliding import SlidingController
from swarm_env.errors import StaleResultError
from swarm_env.studies.sweep import SweepReport, run_sweep, write_json_atomic

__all__ = [
    "DEFAULT_BOUND",
    "DEFAULT_DT",
    "DEFAULT_TRACKING_BOUND",
    "ENVELOPE_GAINS",
    "PAPER_COEFFICIENTS",
    "EnvelopeConfig",
    "TrackingConfig",
    "bench_envelope",
    "bisect_threshold",
    "check_design_point",
    "conservative_bound",
    "fit_linear",
    "format_bench",
    "grid_points",
    "predict",
    "regulation_point",
    "ring_estimate",
    "run_envelope",
    "run_tracking_envelope",
    "tracking_point",
]

#: The paper's fit of (37), for its unpublished parameters (compare signs, not values).
PAPER_COEFFICIENTS: dict[str, float] = {"c0": 12.0, "c1": 1.45, "c2": -0.20}

#: Control period of the study, s. At the default 0.01 s the zero-order hold heats
#: the swarm: within one period B_T u drifts by about dt/(2M) sum |u_i|^2, which at
#: T = 20, J = 5 (|u| ~ 50 N) exceeds what k_T can remove and T runs away (measured:
#: divergence at dt = 0.01 and 0.005 s with the default k_T). At 0.0025 s every
#: corner holds, and the robust statistics of the per-step bound agree with
#: dt = 0.00125 and 0.000625 s (medians within 2 % at four of five test points,
#: 99th percentiles within 10 %); the maximum does not converge in dt, being set by
#: near-collisions (see docs/envelope.md).
DEFAULT_DT: float = 0.0025

#: Gains of the study: the defaults except k_T = 10 (default 2). T starts at 0.45
#: (the fixed initial state) and must reach up to 20; at 2 per second that takes
#: 10 s, at 10 per second 2 s, and the larger k_T holds T within about 2 % through
#: the near-collisions of the small-J corner. k_T / eps_T * dt = 0.125 << 1, so the
#: discrete boundary layer does not chatter.
ENVELOPE_GAINS = ControllerGains(temperature_gain=10.0)

#: Conservative regulation bound of the default sweep (``energetic-swarm envelope``,
#: see docs/envelope.md); used by :func:`check_design_point` without a fit file.
DEFAULT_BOUND: dict[str, float] = {"c0": 49.358, "c1": 1.2002, "c2": -1.6295}

#: Conservative tracking bound of the default tracking sweep (c0..c4).
DEFAULT_TRACKING_BOUND: dict[str, float] = {
    "c0": 113.577,
    "c1": 0.9932,
    "c2": -1.2133,
    "c3": 0.0203,
    "c4": 0.0924,
}

# A run whose temperature exceeds this multiple of its target has diverged.
_DIVERGED = 1e3


# --------------------------------------------------------------------------- config


def _check_range(name: str, rng: Any) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in rng)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low, high), got {rng!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise ValueError(f"{name} must satisfy 0 < low < high (finite), got ({lo}, {hi})")
    return lo, hi


def _check_number(name: str, value: Any, lo: float, hi: float, *, lo_open: bool = True) -> float:
    try:
        val = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    ok = (val > lo if lo_open else val >= lo) and val <= hi and math.isfinite(val)
    if not ok:
        if math.isinf(hi) and math.isinf(lo):
            allowed = "a finite number"
        elif math.isinf(hi):
            allowed = f"a finite number {'>' if lo_open else '>='} {lo:g}"
        else:
            allowed = f"in {'(' if lo_open else '['}{lo:g}, {hi:g}]"
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    return val


def _check_int(name: str, value: Any, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class EnvelopeConfig:
    """Settings of the regulation envelope (Fig. 1, eq. 37).

    Parameters
    ----------
    grid : int
        N >= 2: the grid has N x N points, N values of T times N of J.
    t_range, j_range : (float, float)
        T and J limits of the grid (paper: 5..20 each, eqs. 34-35).
    num_members : int
        M (default 6, the robot swarm's).
    duration : float
        Simulated seconds per run. T and J settle within about 3 s with
        :data:`ENVELOPE_GAINS`; the default 12 s leaves a 3.6 s window after 8.4 s.
    steady_fraction : float
        The steady-state window is the last ``steady_fraction`` of the run (0 < f < 1).
    dt : float
        Control period, s (see :data:`DEFAULT_DT`).
    tol : float
        Bisection tolerance on U, N (> 0): the experimental threshold is found within
        it, from above.
    seed : int
        Seeds the one initial state used by every run (positions in a 3 m ball at
        least 0.5 m apart, velocities N(0, 1) m/s).
    settle_tol : float
        T and J count as settled when ``|T - T_des| < settle_tol T_des`` and likewise
        for J at every step of the window (0 < settle_tol < 1).
    reach_fraction : float
        A point counts as reached (and enters the fits) when T and J are within
        ``settle_tol`` for at least this fraction of the window steps. Below 1 it
        forgives the brief excursions of T during near-collisions that the strict
        ``settled`` flag reports; a point that loses regulation fails it.
    quantile : float
        Also reported: this quantile of the per-step bound over the window (a robust
        companion of the maximum, 0 < q <= 1).
    lp_stride : int
        The per-step bound is sampled every ``lp_stride`` window steps for the
        quantiles (the maximum is exact regardless).
    experimental : bool
        Run the bisection (otherwise only the exact threshold).
    params : SwarmParams, optional
        Default: :class:`SwarmParams` defaults resized to ``num_members``.
    gains : ControllerGains
        Default :data:`ENVELOPE_GAINS`.
    """

    grid: int = 6
    t_range: tuple[float, float] = (5.0, 20.0)
    j_range: tuple[float, float] = (5.0, 20.0)
    num_members: int = 6
    duration: float = 12.0
    steady_fraction: float = 0.3
    dt: float = DEFAULT_DT
    tol: float = 0.05
    seed: int = 0
    settle_tol: float = 0.02
    reach_fraction: float = 0.99
    quantile: float = 0.99
    lp_stride: int = 4
    experimental: bool = True
    params: SwarmParams | None = None
    gains: ControllerGains = field(default_factory=lambda: ENVELOPE_GAINS)

    def __post_init__(self) -> None:
        setf = object.__setattr__
        setf(self, "grid", _check_int("grid", self.grid, 2))
        setf(self, "t_range", _check_range("t_range", self.t_range))
        setf(self, "j_range", _check_range("j_range", self.j_range))
        setf(self, "num_members", _check_int("num_members", self.num_members, 2))
        setf(self, "duration", _check_number("duration (s)", self.duration, 0.0, math.inf))
        frac = _check_number("steady_fraction", self.steady_fraction, 0.0, 1.0)
        if frac >= 1.0:
            raise ValueError(f"steady_fraction must be in (0, 1), got {self.steady_fraction!r}")
        setf(self, "steady_fraction", frac)
        setf(self, "dt", _check_number("dt (s)", self.dt, 0.0, 1.0))
        setf(self, "tol", _check_number("tol (N)", self.tol, 0.0, math.inf))
        setf(self, "seed", _check_int("seed", self.seed, 0))
        setf(self, "settle_tol", _check_number("settle_tol", self.settle_tol, 0.0, 1.0))
        setf(self, "reach_fraction", _check_number("reach_fraction", self.reach_fraction, 0, 1))
        setf(self, "quantile", _check_number("quantile", self.quantile, 0.0, 1.0))
        setf(self, "lp_stride", _check_int("lp_stride", self.lp_stride, 1))
        if self.window_steps < 1 or self.window_start < 1:
            raise ValueError(
                f"duration={self.duration} s with steady_fraction={self.steady_fraction} and "
                f"dt={self.dt} s gives {self.window_start} transient and {self.window_steps} "
                "window steps; both need >= 1"
            )
        params = self.params if self.params is not None else SwarmParams()
        if not isinstance(params, SwarmParams):
            raise TypeError(f"params must be a SwarmParams, got {type(params).__name__}")
        setf(self, "params", params.with_members(self.num_members))
        if not isinstance(self.gains, ControllerGains):
            raise TypeError(f"gains must be a ControllerGains, got {type(self.gains).__name__}")

    @property
    def steps(self) -> int:
        """Control steps per run."""
        return int(round(self.duration / self.dt))

    @property
    def window_start(self) -> int:
        """Index of the first steady-window step."""
        return int(round((1.0 - self.steady_fraction) * self.steps))

    @property
    def window_steps(self) -> int:
        """Steps in the steady window."""
        return self.steps - self.window_start

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready settings (params and gains as nested dicts)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["t_range"] = list(self.t_range)
        out["j_range"] = list(self.j_range)
        out["params"] = self.params.to_dict()
        out["gains"] = asdict(self.gains)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EnvelopeConfig:
        """Inverse of :meth:`to_dict`."""
        data = dict(data)
        data["params"] = SwarmParams(**data["params"])
        data["gains"] = ControllerGains(**data["gains"])
        data["t_range"] = tuple(data["t_range"])
        data["j_range"] = tuple(data["j_range"])
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


@dataclass(frozen=True)
class TrackingConfig(EnvelopeConfig):
    """Settings of the tracking envelope (eq. 40): sinusoidal T_des and J_des.

    T_des = T0 + amplitude_t sin(rate t), J_des = J0 + amplitude_j sin(rate t +
    phase_j), with (T0, J0) on the grid, so T_des' peaks at amplitude_t rate and
    J_des'' at amplitude_j rate^2. ``tol`` and ``experimental`` are not used (the
    tracking threshold is the exact per-step bound). The default 24 s run with a
    30 % window covers 1.15 periods at 1 rad/s.

    Parameters
    ----------
    amplitude_t : float
        >= 0, must stay below the smallest T0 so that T_des > 0.
    amplitude_j : float
        >= 0, must stay below the smallest J0.
    rate : float
        Angular rate of both references, rad/s (> 0).
    phase_j : float
        Phase of J_des, rad.
    """

    duration: float = 24.0
    amplitude_t: float = 2.0
    amplitude_j: float = 2.0
    rate: float = 1.0
    phase_j: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        setf = object.__setattr__
        setf(
            self,
            "amplitude_t",
            _check_number("amplitude_t", self.amplitude_t, 0, 1e9, lo_open=False),
        )
        setf(
            self,
            "amplitude_j",
            _check_number("amplitude_j", self.amplitude_j, 0, 1e9, lo_open=False),
        )
        setf(self, "rate", _check_number("rate (rad/s)", self.rate, 0.0, 1e3))
        setf(self, "phase_j", _check_number("phase_j (rad)", self.phase_j, -1e3, 1e3))
        if self.amplitude_t >= self.t_range[0]:
            raise ValueError(
                f"amplitude_t={self.amplitude_t} must be below the smallest T offset "
                f"{self.t_range[0]} so that T_des stays > 0"
            )
        if self.amplitude_j >= self.j_range[0]:
            raise ValueError(
                f"amplitude_j={self.amplitude_j} must be below the smallest J offset "
                f"{self.j_range[0]} so that J_des stays > 0"
            )


def grid_points(config: EnvelopeConfig) -> list[tuple[float, float]]:
    """The N x N operating points (T, J), T-major."""
    ts = np.linspace(*config.t_range, config.grid)
    js = np.linspace(*config.j_range, config.grid)
    return [(float(t), float(j)) for t in ts for j in js]


def _key(prefix: str, t: float, j: float) -> str:
    return f"{prefix}_T{t:.6g}_J{j:.6g}"


# --------------------------------------------------------------------------- runs


def _model(config: EnvelopeConfig) -> SwarmModel:
    return SwarmModel(config.params)


def _initial(config: EnvelopeConfig) -> tuple[np.ndarray, np.ndarray]:
    # A fresh generator per run: every run starts from the same state (fixed seed).
    return initial_state(config.num_members, config.params.dim, np.random.default_rng(config.seed))


def _regulation_reference(t_des: float, j_des: float, dim: int) -> Reference:
    return Reference.regulation(t_des, j_des, dim)


def _tracking_reference(t0: float, j0: float, config: TrackingConfig) -> Reference:
    dim = config.params.dim
    return Reference(
        Constant((0.0,) * dim),
        Sinusoid(t0, config.amplitude_t, config.rate),
        Sinusoid(j0, config.amplitude_j, config.rate, config.phase_j),
    )


@dataclass
class _PinvRun:
    """What the exact method needs from one pinv closed loop."""

    t: np.ndarray  # (n,) s
    temperature: np.ndarray  # (n,)
    potential: np.ndarray  # (n,)
    temperature_ref: np.ndarray  # (n,)
    potential_ref: np.ndarray  # (n,)
    window_B: np.ndarray  # (w, m, k)
    window_nu: np.ndarray  # (w, m)
    window_umax: np.ndarray  # (w,) max|u_pinv|, N
    window_dmin: np.ndarray  # (w,) smallest pair distance, m
    snapshot: tuple[np.ndarray, np.ndarray, float]  # x, v, t at the window start
    sim_s: float


def _pinv_run(model: SwarmModel, reference: Reference, config: EnvelopeConfig) -> _PinvRun:
    """Closed loop with the unbounded pinv allocation (32), recording the window."""
    sim = SwarmSimulation(
        model, reference, controller=SlidingController(config.gains), dt=config.dt
    )
    sim.reset(*_initial(config))
    n, w0 = config.steps, config.window_start
    m, k = model.dim + 2, model.dim * model.num_members
    t = np.empty(n)
    temp, pot, temp_ref, pot_ref = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    w = n - w0
    wb, wnu, wu, wd = np.empty((w, m, k)), np.empty((w, m)), np.empty(w), np.empty(w)
    snapshot = None
    t0 = time.perf_counter()
    for i in range(n):
        if i == w0:
            snapshot = (sim.x.copy(), sim.v.copy(), sim.t)
        x = sim.x
        rec = sim.step()
        out = rec.evaluation.outputs
        ref = reference.sample(rec.t)
        t[i], temp[i], pot[i] = rec.t, out.temperature, out.potential
        temp_ref[i], pot_ref[i] = ref.temperature, ref.potential
        if not (math.isfinite(out.temperature) and out.temperature < _DIVERGED * ref.temperature):
            raise RuntimeError(
                f"closed loop diverged at t={rec.t:.3f} s (T={out.temperature:.3g} for "
                f"T_des={ref.temperature:.3g}); reduce dt (now {config.dt} s)"
            )
        if i >= w0:
            j = i - w0
            wb[j], wnu[j] = rec.evaluation.effectiveness, rec.control.nu
            wu[j] = float(np.max(np.abs(rec.u)))
            wd[j] = float(pdist(x).min())
    assert snapshot is not None
    return _PinvRun(
        t, temp, pot, temp_ref, pot_ref, wb, wnu, wu, wd, snapshot, time.perf_counter() - t0
    )


class _LpCache:
    """Per-step LP values (and minimisers) of the window, computed once each, timed."""

    def __init__(self, run: _PinvRun) -> None:
        self.run = run
        self.values: dict[int, float] = {}
        self.solutions: dict[int, np.ndarray] = {}
        self.seconds = 0.0

    def __call__(self, j: int) -> float:
        if j not in self.values:
            t0 = time.perf_counter()
            val, u = min_feasible_allocation(self.run.window_B[j], self.run.window_nu[j])
            self.seconds += time.perf_counter() - t0
            self.values[j] = val
            if u is not None:
                self.solutions[j] = u
        return self.values[j]


def _upper_bounds(lp: _LpCache) -> np.ndarray:
    """A cheap upper bound on the LP value at every window step.

    Any ``u`` with ``B u = nu`` bounds the LP value by ``max|u|``: the pinv answer
    does, and so does the LP minimiser of the nearest solved step moved onto this
    step's constraint, ``u_s + B^+ (nu - B u_s)``. Steps a few milliseconds apart
    differ little, so the second bound is nearly tight. A candidate whose residual
    shows that ``B`` lost rank is not used.
    """
    run = lp.run
    ub = run.window_umax.copy()
    solved = np.array(sorted(lp.solutions), dtype=int)
    if solved.size == 0:
        return ub
    w = ub.size
    j = np.arange(w)
    pos = np.clip(np.searchsorted(solved, j), 1, max(solved.size - 1, 1))
    left, right = solved[pos - 1], solved[np.minimum(pos, solved.size - 1)]
    near = np.where(np.abs(j - left) <= np.abs(right - j), left, right)
    u0 = np.stack([lp.solutions[int(s)] for s in near])  # (w, k)
    B, nu = run.window_B, run.window_nu
    resid = nu - np.einsum("wmk,wk->wm", B, u0)
    cand = u0 + np.einsum("wkm,wm->wk", np.linalg.pinv(B), resid)
    err = np.max(np.abs(np.einsum("wmk,wk->wm", B, cand) - nu), axis=1)
    ok = err <= 1e-9 * np.maximum(1.0, np.max(np.abs(nu), axis=1))
    ub[ok] = np.minimum(ub[ok], np.max(np.abs(cand[ok]), axis=1))
    for s, val in lp.values.items():
        ub[s] = val
    return ub


def _exact_max(lp: _LpCache) -> tuple[float, int]:
    """Max of the per-step LP value over the window, exact, with few LP solves.

    Steps are visited by decreasing upper bound (:func:`_upper_bounds`); once the
    bound falls to the running maximum no later step can exceed it.
    """
    best, arg = -math.inf, -1
    for j, val in lp.values.items():  # samples already computed seed the maximum
        if val > best:
            best, arg = val, j
    ub = _upper_bounds(lp)
    for j in np.argsort(-ub, kind="stable"):
        if ub[j] <= best:
            break
        val = lp(int(j))
        if val > best:
            best, arg = val, int(j)
    return float(best), arg


def _settling(run: _PinvRun, config: EnvelopeConfig, w0: int) -> dict[str, Any]:
    """Relative T and J errors over the window, and when they last left the band."""
    et = np.abs(run.temperature - run.temperature_ref) / run.temperature_ref
    ej = np.abs(run.potential - run.potential_ref) / run.potential_ref
    out_band = (et >= config.settle_tol) | (ej >= config.settle_tol)
    last_out = np.flatnonzero(out_band)
    settle_time = 0.0 if last_out.size == 0 else float(run.t[last_out[-1]] + config.dt)
    fraction = float(1.0 - out_band[w0:].mean())
    return {
        "settled": bool(not out_band[w0:].any()),
        "settled_fraction": fraction,
        "reached": fraction >= config.reach_fraction,
        "T_rel_error_max": float(et[w0:].max()),
        "J_rel_error_max": float(ej[w0:].max()),
        "T_rel_error_mean": float(et[w0:].mean()),
        "J_rel_error_mean": float(ej[w0:].mean()),
        "settle_time_s": settle_time,
    }


def _qp_window(
    model: SwarmModel,
    reference: Reference,
    config: EnvelopeConfig,
    snapshot: tuple[np.ndarray, np.ndarray, float],
    bound: float,
    *,
    stop_at_infeasible: bool = True,
) -> dict[str, Any]:
    """Bounded-QP closed loop over the steady window from the pinv state at its start.

    Returns ``feasible``, ``infeasible_steps``, ``first_infeasible_t`` (s),
    ``steps`` and the largest relative T and J errors of the steps run.
    """
    sim = SwarmSimulation(
        model,
        reference,
        controller=SlidingController(config.gains),
        dt=config.dt,
        allocation="qp",
        bounds=float(bound),
    )
    x, v, t = snapshot
    sim.reset(x, v, t)
    infeasible, first, steps = 0, None, 0
    err_t = err_j = 0.0
    for _ in range(config.window_steps):
        rec = sim.step()
        steps += 1
        out, ref = rec.evaluation.outputs, reference.sample(rec.t)
        err_t = max(err_t, abs(out.temperature - ref.temperature) / ref.temperature)
        err_j = max(err_j, abs(out.potential - ref.potential) / ref.potential)
        if not rec.allocation.feasible:
            infeasible += 1
            if first is None:
                first = rec.t
            if stop_at_infeasible:
                break
    return {
        "feasible": infeasible == 0,
        "infeasible_steps": infeasible,
        "first_infeasible_t": first,
        "steps": steps,
        "T_rel_error_max": err_t,
        "J_rel_error_max": err_j,
    }


def bisect_threshold(
    model: SwarmModel,
    reference: Reference,
    config: EnvelopeConfig,
    snapshot: tuple[np.ndarray, np.ndarray, float],
    lower: float,
    upper: float,
) -> dict[str, Any]:
    """Smallest U (within ``config.tol``, from above) keeping the QP window feasible.

    Parameters
    ----------
    model, reference, config
        The run.
    snapshot : (x, v, t)
        State at the window start (from the pinv run).
    lower : float
        A bound known to be infeasible (or a lower bound on the threshold), N.
    upper : float
        A bound known to be feasible, N.

    Returns
    -------
    dict
        ``threshold`` (N, the smallest feasible U tried), ``lower`` (largest
        infeasible U tried), ``trials``, ``qp_steps``, ``seconds``, ``log`` (the
        (U, feasible) pairs in order).
    """
    if not (math.isfinite(lower) and math.isfinite(upper) and 0 <= lower <= upper):
        raise ValueError(f"need a finite bracket 0 <= lower <= upper, got [{lower}, {upper}]")
    lo, hi = float(lower), float(upper)
    trials, steps, log = 0, 0, []
    t0 = time.perf_counter()
    while hi - lo > config.tol:
        mid = 0.5 * (lo + hi)
        res = _qp_window(model, reference, config, snapshot, mid)
        trials += 1
        steps += res["steps"]
        log.append([mid, res["feasible"]])
        if res["feasible"]:
            hi = mid
        else:
            lo = mid
    return {
        "threshold": hi,
        "lower": lo,
        "trials": trials,
        "qp_steps": steps,
        "seconds": time.perf_counter() - t0,
        "log": log,
    }


def regulation_point(t_des: float, j_des: float, config: EnvelopeConfig) -> dict[str, Any]:
    """Steady-state threshold at one operating point, exact and (optionally) by bisection.

    Parameters
    ----------
    t_des, j_des : float
        Operating point (> 0).
    config : EnvelopeConfig

    Returns
    -------
    dict
        ``T``, ``J``, ``exact`` (N), ``experimental`` (N or None), ``diff``
        (experimental - exact), ``q_bound`` (the ``config.quantile`` quantile of the
        per-step bound), ``median_bound``, ``max_pinv_u``, ``min_distance`` (m, the
        closest pair in the window), the settling check of :func:`_settling`,
        bisection details and timings (s).
    """
    t_des = _check_number("T", t_des, 0.0, math.inf)
    j_des = _check_number("J", j_des, 0.0, math.inf)
    t_start = time.perf_counter()
    model = _model(config)
    reference = _regulation_reference(t_des, j_des, model.dim)
    run = _pinv_run(model, reference, config)
    lp = _LpCache(run)
    samples = np.array([lp(j) for j in range(0, config.window_steps, config.lp_stride)])
    exact, arg = _exact_max(lp)
    lower = lp(0)
    upper = float(run.window_umax.max()) * (1 + 1e-9)
    out: dict[str, Any] = {
        "T": t_des,
        "J": j_des,
        "exact": exact,
        "exact_t": float(run.t[config.window_start + arg]),
        "q_bound": float(np.quantile(samples, config.quantile)),
        "median_bound": float(np.median(samples)),
        "max_pinv_u": float(run.window_umax.max()),
        "min_distance": float(run.window_dmin.min()),
        "ring_estimate": ring_estimate(t_des, j_des, config.params),
    }
    out.update(_settling(run, config, config.window_start))
    lp_calls, lp_s = len(lp.values), lp.seconds
    if config.experimental:
        bis = bisect_threshold(model, reference, config, run.snapshot, lower, upper)
        out.update(
            experimental=bis["threshold"],
            experimental_lower=bis["lower"],
            diff=bis["threshold"] - exact,
            trials=bis["trials"],
            qp_steps=bis["qp_steps"],
            bisect_s=bis["seconds"],
            bisect_log=bis["log"],
        )
    else:
        out.update(experimental=None, diff=None, trials=0, qp_steps=0, bisect_s=0.0)
    out.update(
        lp_calls=lp_calls,
        lp_s=lp_s,
        sim_s=run.sim_s,
        total_s=time.perf_counter() - t_start,
        window_steps=config.window_steps,
    )
    return out


def _rate_sensitivity(run: _PinvRun, dim: int, steps: Any, delta: float = 1.0) -> list[float]:
    """Mean d(LP value)/d(T_des') and d(LP value)/d(J_des'') over window steps.

    ``nu_T`` contains ``+T_des'`` and ``nu_J`` contains ``+J_des''`` additively, so a
    central difference of the LP in those entries is the direct effect of the
    reference rates at a fixed state (N per unit rate).
    """
    out = []
    for row in (dim, dim + 1):
        vals = []
        for j in steps:
            bmat, nu = run.window_B[j], run.window_nu[j]
            e = np.zeros_like(nu)
            e[row] = delta
            hi = min_feasible_allocation(bmat, nu + e)[0]
            lo = min_feasible_allocation(bmat, nu - e)[0]
            vals.append((hi - lo) / (2.0 * delta))
        out.append(float(np.mean(vals)))
    return out


def tracking_point(t0: float, j0: float, config: TrackingConfig) -> dict[str, Any]:
    """Per-step thresholds along sinusoidal T_des, J_des centred on (t0, j0).

    The exact per-step bound is sampled every ``config.lp_stride`` window steps
    together with the regressors of (40) evaluated on the reference: T_des, J_des,
    T_des' and J_des''.

    Returns
    -------
    dict
        ``T0``, ``J0``, ``samples`` (dict of equal-length lists ``t``, ``T``, ``J``,
        ``T_rate``, ``J_accel``, ``bound``), ``max_bound`` (N), the settling check
        (relative to the moving references), timings.
    """
    t0 = _check_number("T0", t0, 0.0, math.inf)
    j0 = _check_number("J0", j0, 0.0, math.inf)
    start = time.perf_counter()
    model = _model(config)
    reference = _tracking_reference(t0, j0, config)
    run = _pinv_run(model, reference, config)
    lp = _LpCache(run)
    w0 = config.window_start
    idx = list(range(0, config.window_steps, config.lp_stride))
    cols: dict[str, list[float]] = {k: [] for k in ("t", "T", "J", "T_rate", "J_accel", "bound")}
    for j in idx:
        t = float(run.t[w0 + j])
        ref = reference.sample(t)
        cols["t"].append(t)
        cols["T"].append(ref.temperature)
        cols["J"].append(ref.potential)
        cols["T_rate"].append(ref.temperature_rate)
        cols["J_accel"].append(ref.potential_accel)
        cols["bound"].append(lp(j))
    sens = _rate_sensitivity(run, model.dim, range(0, config.window_steps, 10 * config.lp_stride))
    out: dict[str, Any] = {
        "T0": t0,
        "J0": j0,
        "samples": cols,
        "sensitivity_T_rate": sens[0],
        "sensitivity_J_accel": sens[1],
        "max_bound": float(max(cols["bound"])),
        "q_bound": float(np.quantile(cols["bound"], config.quantile)),
        "min_distance": float(run.window_dmin.min()),
    }
    out.update(_settling(run, config, w0))
    out.update(lp_calls=len(lp.values), lp_s=lp.seconds, sim_s=run.sim_s)
    out["total_s"] = time.perf_counter() - start
    return out


def ring_estimate(t_des: float, j_des: float, params: SwarmParams) -> float:
    """Scale of the steady-state force bound: members on a ring, radial forces only.

    Holding J'' = 0 needs ``nu_J = -xi``; in steady state ``xi`` is the kinetic
    term ``sum |v_i - vbar|^2 = 2 M T`` plus the pair term
    ``g sum_pairs (A - B r_ij)`` (repulsion minus attraction times distance). With
    uniform weights the potential row of B is ``g (x_i - xbar)``, so radial forces
    ``u_i = c (x_i - xbar)`` deliver it with
    ``|u_i| = |nu_J| / (g sqrt(2 M J))`` when every member sits at the RMS radius
    ``sqrt(2 J / M)``. Evaluated for M members evenly on that ring (planar), it
    tracks the median of the per-step bound (not its maximum, which the
    near-collisions set); see docs/envelope.md.

    Parameters
    ----------
    t_des, j_des : float
        Operating point.
    params : SwarmParams
        Uniform mass, gain and weights of 1 are assumed for the weights.

    Returns
    -------
    float
        Force scale, N.
    """
    m = params.num_members
    g = float(np.mean(params.input_gain / params.mass))
    radius = math.sqrt(2.0 * j_des / m)
    ang = 2.0 * math.pi * np.arange(m) / m
    ring = radius * np.column_stack([np.cos(ang), np.sin(ang)])
    pair = pdist(ring)
    demand = 2.0 * m * t_des + g * float(np.sum(params.repulsion - params.attraction * pair))
    return demand / (g * math.sqrt(2.0 * m * j_des))


def _regulation_job(params: dict[str, Any]) -> dict[str, Any]:
    """Sweep job: one grid point (top-level so that it pickles)."""
    config = EnvelopeConfig.from_dict(params["config"])
    return regulation_point(params["T"], params["J"], config)


def _tracking_job(params: dict[str, Any]) -> dict[str, Any]:
    config = TrackingConfig.from_dict(params["config"])
    return tracking_point(params["T"], params["J"], config)


# --------------------------------------------------------------------------- fits


def fit_linear(x: np.ndarray, y: np.ndarray) -> dict[str, Any]:
    """Least squares ``y ~ c0 + sum_i c_i x_i``.

    Parameters
    ----------
    x : (n, p) array
        Regressors (e.g. columns T, J).
    y : (n,) array
        Thresholds, N.

    Returns
    -------
    dict
        ``c0`` .. ``cp``, ``r2`` (coefficient of determination; 1 when y is
        constant and fitted exactly), ``max_residual`` (largest ``|y - yhat|``, N),
        ``rms_residual`` (N), ``n``.

    Raises
    ------
    ValueError
        Fewer points than coefficients, or non-finite data.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    n, p = x.shape
    if y.shape != (n,):
        raise ValueError(f"y must have shape ({n},) to match x {x.shape}, got {y.shape}")
    if n < p + 1:
        raise ValueError(f"need at least {p + 1} points to fit {p + 1} coefficients, got {n}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("fit data must be finite")
    design = np.hstack([np.ones((n, 1)), x])
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    resid = y - design @ coef
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    ss_res = float(np.sum(resid**2))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else (1.0 if ss_res < 1e-12 else 0.0)
    out: dict[str, Any] = {f"c{i}": float(c) for i, c in enumerate(coef)}
    out.update(
        r2=r2,
        max_residual=float(np.max(np.abs(resid))),
        rms_residual=float(np.sqrt(ss_res / n)),
        n=n,
    )
    return out


def predict(coefficients: dict[str, float], x: np.ndarray) -> np.ndarray:
    """``c0 + sum_i c_i x_i`` for rows of ``x`` ((n, p) or (p,)), N."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    p = x.shape[1]
    missing = [f"c{i}" for i in range(p + 1) if f"c{i}" not in coefficients]
    if missing:
        raise ValueError(f"coefficients {missing} missing for {p} regressors")
    c = np.array([coefficients[f"c{i}"] for i in range(1, p + 1)])
    return coefficients["c0"] + x @ c


def conservative_bound(fit: dict[str, Any], x: np.ndarray, y: np.ndarray) -> dict[str, float]:
    """The fitted plane with c0 raised so that every ``y`` lies on or below it.

    Parameters
    ----------
    fit : dict
        From :func:`fit_linear` on the same regressors.
    x : (n, p) array
    y : (n,) array
        The values to cover (e.g. max of exact and experimental per point), N.

    Returns
    -------
    dict
        ``c0`` .. ``cp`` and ``shift`` (how much c0 was raised, N, >= 0).
    """
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    p = x.shape[1]
    coeffs = {f"c{i}": float(fit[f"c{i}"]) for i in range(p + 1)}
    excess = np.asarray(y, dtype=float) - predict(coeffs, x)
    # A relative nudge keeps the points on or below the plane despite rounding.
    shift = max(0.0, float(excess.max()))
    shift += 1e-9 * max(1.0, abs(coeffs["c0"]) + shift)
    coeffs["c0"] += shift
    coeffs["shift"] = shift
    return coeffs


def _signs(fit: dict[str, Any]) -> dict[str, Any]:
    return {
        "grows_with_T": fit["c1"] > 0,
        "falls_with_J": fit["c2"] < 0,
        "matches_paper": bool(fit["c1"] > 0 and fit["c2"] < 0),
    }


# --------------------------------------------------------------------------- sweeps

_CSV_COLUMNS = (
    "T",
    "J",
    "exact",
    "experimental",
    "diff",
    "q_bound",
    "median_bound",
    "ring_estimate",
    "max_pinv_u",
    "min_distance",
    "settled",
    "settled_fraction",
    "reached",
    "T_rel_error_max",
    "J_rel_error_max",
    "settle_time_s",
    "trials",
    "lp_calls",
    "lp_s",
    "sim_s",
    "bisect_s",
    "total_s",
)


def _write_csv(path: Path, rows: list[dict[str, Any]], columns: tuple[str, ...]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in columns})
    tmp.replace(path)


def _prepare(out: str | Path, fresh: bool, prefix: str) -> Path:
    out = Path(out)
    if fresh:
        # Only this study's points: a tracking sweep may share the folder.
        for sub in ("results", "failed"):
            for path in (out / sub).glob(f"{prefix}_*.json"):
                path.unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    return out


def _summarise_regulation(
    config: EnvelopeConfig, report: SweepReport, keys: dict[str, tuple[float, float]]
) -> dict[str, Any]:
    points = [report.results[k] for k in keys if k in report.results]
    failed = [{"T": keys[k][0], "J": keys[k][1], "error": report.errors[k]} for k in report.failed]
    fit_pts = [p for p in points if p["reached"]]
    basis = (
        f"reached: T and J within {100 * config.settle_tol:g} % for at least "
        f"{100 * config.reach_fraction:g} % of the window"
    )
    summary: dict[str, Any] = {
        "study": "regulation",
        "points": points,
        "failed": failed,
        "unsettled": [{"T": p["T"], "J": p["J"]} for p in points if not p["settled"]],
        "unreached": [
            {"T": p["T"], "J": p["J"], "settled_fraction": p["settled_fraction"]}
            for p in points
            if not p["reached"]
        ],
        "fit_points": basis,
        "paper": PAPER_COEFFICIENTS,
        "config": config.to_dict(),
        "params": config.params.to_dict(),
        "gains": asdict(config.gains),
    }
    if len(fit_pts) >= 3:
        x = np.array([[p["T"], p["J"]] for p in fit_pts])
        exact = np.array([p["exact"] for p in fit_pts])
        fit = fit_linear(x, exact)
        cover = exact.copy()
        if config.experimental:
            expv = np.array([p["experimental"] for p in fit_pts])
            cover = np.maximum(exact, expv)
            summary["fit_experimental"] = fit_linear(x, expv)
        bound = conservative_bound(fit, x, cover)
        summary["fit"] = fit
        summary["bound"] = bound
        summary["bound_covers"] = "max(exact, experimental)" if config.experimental else "exact"
        summary["fit_quantile"] = fit_linear(x, np.array([p["q_bound"] for p in fit_pts]))
        summary["fit_median"] = fit_linear(x, np.array([p["median_bound"] for p in fit_pts]))
        summary["signs"] = _signs(fit)
        summary["signs_quantile"] = _signs(summary["fit_quantile"])
    if config.experimental and points:
        diffs = np.array([p["diff"] for p in points])
        rel = diffs / np.array([p["exact"] for p in points])
        summary["agreement"] = {
            "max_abs_diff": float(np.max(np.abs(diffs))),
            "mean_diff": float(np.mean(diffs)),
            "median_abs_diff": float(np.median(np.abs(diffs))),
            "max_abs_rel_diff": float(np.max(np.abs(rel))),
            "within_tol": int(np.sum(np.abs(diffs) <= config.tol)),
            "n": len(points),
            "tol": config.tol,
        }
    summary["timing"] = {
        "wall_s": report.wall_time_s,
        "computed": len(report.done),
        "loaded": len(report.skipped),
        "cpu_s": float(sum(p["total_s"] for p in points)),
        "lp_s": float(sum(p["lp_s"] for p in points)),
        "sim_s": float(sum(p["sim_s"] for p in points)),
        "bisect_s": float(sum(p.get("bisect_s", 0.0) for p in points)),
    }
    return summary


def _sweep(jobs, fn, out, workers, ray, address, progress, desc) -> SweepReport:
    try:
        return run_sweep(
            jobs,
            fn,
            out,
            workers=workers,
            ray=ray,
            address=address,
            progress=progress,
            desc=desc,
        )
    except StaleResultError as exc:
        # Settings changed since the stored points were computed.
        raise StaleResultError(f"{exc} (or recompute with --fresh / fresh=True)") from None


def run_envelope(
    config: EnvelopeConfig,
    out: str | Path,
    *,
    workers: int | None = None,
    ray: bool = False,
    address: str | None = None,
    progress: bool = True,
    fresh: bool = False,
    plot: bool = True,
) -> dict[str, Any]:
    """Sweep the regulation grid, fit (37) and write ``envelope.{csv,json,png}``.

    Parameters
    ----------
    config : EnvelopeConfig
    out : path
        Output folder; per-point results go to ``out/results`` (resumable).
    workers, ray, address, progress
        See :func:`swarm_env.studies.sweep.run_sweep`.
    fresh : bool
        Delete stored per-point results first (otherwise finished points are reused).
    plot : bool
        Write ``envelope.png``.

    Returns
    -------
    dict
        The content of ``envelope.json`` plus ``files`` (name -> path).
    """
    out = _prepare(out, fresh, "reg")
    keys = {_key("reg", t, j): (t, j) for t, j in grid_points(config)}
    cfg = config.to_dict()
    jobs = [(k, {"T": t, "J": j, "config": cfg}) for k, (t, j) in keys.items()]
    report = _sweep(jobs, _regulation_job, out, workers, ray, address, progress, "envelope")
    summary = _summarise_regulation(config, report, keys)
    files = {"json": out / "envelope.json", "csv": out / "envelope.csv"}
    _write_csv(files["csv"], summary["points"], _CSV_COLUMNS)
    if plot and "fit" in summary:
        files["png"] = _plot_regulation(summary, out / "envelope.png")
    summary["files"] = {k: str(v) for k, v in files.items()}
    write_json_atomic(files["json"], summary)
    return summary


def run_tracking_envelope(
    config: TrackingConfig,
    out: str | Path,
    *,
    workers: int | None = None,
    ray: bool = False,
    address: str | None = None,
    progress: bool = True,
    fresh: bool = False,
    plot: bool = True,
) -> dict[str, Any]:
    """Sweep sinusoidal references around the grid, fit (40), write ``tracking.{csv,json,png}``.

    The fit is over per-step samples (every ``config.lp_stride`` window steps of
    every run), regressors T_des, J_des, T_des', J_des'' on the reference; the
    conservative bound covers every sample. ``tracking.csv`` holds the samples.

    Returns
    -------
    dict
        The content of ``tracking.json`` plus ``files``.
    """
    out = _prepare(out, fresh, "trk")
    keys = {_key("trk", t, j): (t, j) for t, j in grid_points(config)}
    cfg = config.to_dict()
    jobs = [(k, {"T": t, "J": j, "config": cfg}) for k, (t, j) in keys.items()]
    report = _sweep(jobs, _tracking_job, out, workers, ray, address, progress, "tracking")
    runs = [report.results[k] for k in keys if k in report.results]
    regress = ("T", "J", "T_rate", "J_accel")
    head = ("T0", "J0", "reached", "t", *regress, "bound")
    rows = [
        dict(zip(head, (r["T0"], r["J0"], r["reached"], *vals), strict=True))
        for r in runs
        for vals in zip(*(r["samples"][c] for c in ("t", *regress, "bound")), strict=True)
    ]
    fit_rows = [r for r in rows if r["reached"]]
    fit_runs = [r for r in runs if r["reached"]]
    summary: dict[str, Any] = {
        "study": "tracking",
        "regressors": ["T", "J", "T_rate (T_des')", "J_accel (J_des'')"],
        "points": [{k: v for k, v in r.items() if k != "samples"} for r in runs],
        "failed": [
            {"T0": keys[k][0], "J0": keys[k][1], "error": report.errors[k]} for k in report.failed
        ],
        "unsettled": [{"T0": r["T0"], "J0": r["J0"]} for r in runs if not r["settled"]],
        "unreached": [{"T0": r["T0"], "J0": r["J0"]} for r in runs if not r["reached"]],
        "samples": len(rows),
        "fit_samples": "per-step samples of the reached runs",
        "config": config.to_dict(),
        "params": config.params.to_dict(),
        "gains": asdict(config.gains),
        "paper": {"c0": 12.0, "c1": 1.45, "c2": -0.20, "note": "c3, c4 not published"},
    }
    if len(fit_rows) >= 5:
        x = np.array([[r[c] for c in regress] for r in fit_rows])
        y = np.array([r["bound"] for r in fit_rows])
        fit = fit_linear(x, y)
        summary["fit"] = fit
        summary["bound"] = conservative_bound(fit, x, y)
        # The bound covering all but the top (1 - quantile) of the samples: the
        # near-collision spikes set the strict one.
        excess = y - predict(fit, x)
        qb = {f"c{i}": fit[f"c{i}"] for i in range(5)}
        qb["shift"] = float(max(0.0, np.quantile(excess, config.quantile)))
        qb["c0"] += qb["shift"]
        qb["covers"] = config.quantile
        summary["bound_quantile"] = qb
        # Per-run maxima against the run's offsets: the regulation-style view.
        xr = np.array([[r["T0"], r["J0"]] for r in fit_runs])
        if len(fit_runs) >= 3:
            ymax = np.array([r["max_bound"] for r in fit_runs])
            summary["fit_run_max"] = fit_linear(xr, ymax)
        summary["signs"] = _signs(fit)
    if fit_runs:
        summary["sensitivity"] = {
            "T_rate": float(np.mean([r["sensitivity_T_rate"] for r in fit_runs])),
            "J_accel": float(np.mean([r["sensitivity_J_accel"] for r in fit_runs])),
            "note": "mean central difference of the LP value in nu_T / nu_J at fixed "
            "states (N per unit of T_des' / J_des''), the direct effect that c3 / c4 "
            "estimate; within a run J_des'' = -rate^2 (J_des - J0), so c4 also absorbs "
            "the curvature of the surface in J",
        }
    summary["timing"] = {
        "wall_s": report.wall_time_s,
        "computed": len(report.done),
        "loaded": len(report.skipped),
        "cpu_s": float(sum(r["total_s"] for r in runs)),
        "lp_s": float(sum(r["lp_s"] for r in runs)),
    }
    files = {"json": out / "tracking.json", "csv": out / "tracking.csv"}
    _write_csv(files["csv"], rows, head)
    if plot and "fit" in summary:
        files["png"] = _plot_tracking(summary, fit_rows, out / "tracking.png")
    summary["files"] = {k: str(v) for k, v in files.items()}
    write_json_atomic(files["json"], summary)
    return summary


# --------------------------------------------------------------------------- plots


def _plot_regulation(summary: dict[str, Any], path: Path) -> Path:
    """Fig. 1: heat map and contours of the exact threshold, experimental points, fit.

    Points that were not reached are left blank (they are not steady states at
    their (T, J)) and marked with a red x.
    """
    import matplotlib.pyplot as plt

    from swarm_env.output import plots  # noqa: F401  (selects the Agg backend)

    pts = summary["points"]
    ts = sorted({p["T"] for p in pts})
    js = sorted({p["J"] for p in pts})
    grid = np.full((len(js), len(ts)), np.nan)
    for p in pts:
        if p["reached"]:
            grid[js.index(p["J"]), ts.index(p["T"])] = p["exact"]
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4.2))
    ax = axes[0]
    tt, jj = np.meshgrid(ts, js)
    mesh = ax.contourf(tt, jj, grid, levels=14, cmap="viridis")
    lines = ax.contour(tt, jj, grid, levels=7, colors="w", linewidths=0.7)
    ax.clabel(lines, fmt="%.0f", fontsize=7)
    fig.colorbar(mesh, ax=ax, label="exact threshold (N)")
    bound = summary["bound"]
    fitted = predict(bound, np.column_stack([tt.ravel(), jj.ravel()])).reshape(tt.shape)
    cs = ax.contour(tt, jj, fitted, levels=6, colors="r", linestyles="--", linewidths=0.8)
    ax.clabel(cs, fmt="%.0f", fontsize=7)
    ax.plot([p["T"] for p in pts], [p["J"] for p in pts], "k.", ms=3)
    brief = [p for p in pts if p["reached"] and not p["settled"]]
    lost = [p for p in pts if not p["reached"]]
    if brief:
        ax.plot(
            [p["T"] for p in brief],
            [p["J"] for p in brief],
            "o",
            color="orange",
            mfc="none",
            ms=6,
            label="brief T excursion",
        )
    if lost:
        ax.plot([p["T"] for p in lost], [p["J"] for p in lost], "rx", ms=8, label="not reached")
    if brief or lost:
        ax.legend(fontsize=7, loc="upper right", framealpha=0.9)
    pad_t, pad_j = 0.03 * (ts[-1] - ts[0]), 0.03 * (js[-1] - js[0])
    ax.set_xlim(ts[0] - pad_t, ts[-1] + pad_t)  # keep the edge markers visible
    ax.set_ylim(js[0] - pad_j, js[-1] + pad_j)
    ax.set_xlabel("T_des")
    ax.set_ylabel("J_des")
    ax.set_title("exact threshold (N); red dashed: conservative plane", fontsize=9)
    ax = axes[1]
    colors = plt.get_cmap("viridis")(np.linspace(0, 0.9, len(js)))
    for j, c in zip(js, colors, strict=True):
        row = sorted((p for p in pts if p["J"] == j and p["reached"]), key=lambda p: p["T"])
        tv = [p["T"] for p in row]
        ax.plot(tv, [p["exact"] for p in row], "-", color=c, lw=1.2, label=f"J={j:g}")
        if row and row[0].get("experimental") is not None:
            ax.plot(tv, [p["experimental"] for p in row], "o", color=c, ms=4, mfc="none")
    ax.plot([], [], "ko", mfc="none", ms=4, label="experimental")
    ax.set_xlabel("T_des")
    ax.set_ylabel("threshold U (N)")
    f = summary["fit"]
    ax.set_title(
        f"exact (lines), bisection (circles); fit {f['c0']:.1f} {f['c1']:+.2f} T "
        f"{f['c2']:+.2f} J, R2 {f['r2']:.2f}",
        fontsize=9,
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def _plot_tracking(summary: dict[str, Any], rows: list[dict[str, Any]], path: Path) -> Path:
    import matplotlib.pyplot as plt

    from swarm_env.output import plots  # noqa: F401

    y = np.array([r["bound"] for r in rows])
    x = np.array([[r["T"], r["J"], r["T_rate"], r["J_accel"]] for r in rows])
    yhat = predict(summary["fit"], x)
    fig, ax = plt.subplots(figsize=(5.2, 4.4))
    ax.plot(yhat, y, ".", ms=2, alpha=0.4)
    lim = [0, float(max(y.max(), yhat.max())) * 1.05]
    ax.plot(lim, lim, "k--", lw=0.8, label="y = fit")
    shift = summary["bound"]["shift"]
    ax.plot(lim, [lim[0] + shift, lim[1] + shift], "r--", lw=0.8, label="conservative bound")
    ax.set_xlabel("fit (40) (N)")
    ax.set_ylabel("per-step minimum feasible bound (N)")
    ax.set_title(f"tracking fit, R2 {summary['fit']['r2']:.2f}", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- check


def _load_bound(fit: str | Path | dict[str, Any] | None, tracking: bool) -> dict[str, float]:
    if fit is None:
        return dict(DEFAULT_TRACKING_BOUND if tracking else DEFAULT_BOUND)
    if isinstance(fit, dict):
        data = fit
    else:
        import json

        path = Path(fit)
        if not path.exists():
            raise FileNotFoundError(f"fit file {path} does not exist")
        data = json.loads(path.read_text())
    bound = data.get("bound", data)
    need = ["c0", "c1", "c2", "c3", "c4"] if tracking else ["c0", "c1", "c2"]
    missing = [c for c in need if c not in bound]
    if missing:
        what = "a tracking fit (tracking.json)" if tracking else "an envelope fit"
        raise ValueError(f"the fit lacks {missing}: T_rate/J_accel need {what}")
    return {c: float(bound[c]) for c in need}


def _as_tracking(config: EnvelopeConfig) -> TrackingConfig:
    """The run settings of ``config`` as a :class:`TrackingConfig` (its default duration)."""
    common = {f.name: getattr(config, f.name) for f in dataclasses.fields(EnvelopeConfig)}
    common["duration"] = TrackingConfig.duration
    return TrackingConfig(**common)


def check_design_point(
    t_des: float,
    j_des: float,
    u_max: float,
    *,
    t_rate: float = 0.0,
    j_accel: float = 0.0,
    fit: str | Path | dict[str, Any] | None = None,
    simulate: bool = False,
    config: EnvelopeConfig | None = None,
) -> dict[str, Any]:
    """Is the design point inside the envelope (38): ``c0 + c1 T + c2 J (+ ...) <= u_max``?

    Parameters
    ----------
    t_des, j_des : float
        Operating point (> 0).
    u_max : float
        Actuator bound, N (> 0).
    t_rate, j_accel : float
        Peak T_des' and J_des'' of a tracking design; non-zero values use the
        tracking bound (40).
    fit : path or dict, optional
        ``envelope.json`` / ``tracking.json`` (their ``bound``), or coefficients;
        default the bounds of the documented default sweeps.
    simulate : bool
        Confirm with a closed loop: pinv through the transient, then the bounded QP
        at ``U = u_max`` over the steady window (the protocol of the experimental
        threshold). With rates, the references are sinusoids around (T, J) with
        those peak rates at ``config.rate``.
    config : EnvelopeConfig, optional
        Run settings for ``simulate`` (default :class:`EnvelopeConfig` or, with
        rates, :class:`TrackingConfig`).

    Returns
    -------
    dict
        ``predicted`` (N), ``margin`` (``u_max - predicted``, N), ``inside``,
        ``extrapolated`` (outside the fitted grid), and with ``simulate`` a
        ``simulation`` dict (``feasible``, ``infeasible_steps``, settling).
    """
    t_des = _check_number("T", t_des, 0.0, math.inf)
    j_des = _check_number("J", j_des, 0.0, math.inf)
    u_max = _check_number("u_max (N)", u_max, 0.0, math.inf)
    t_rate = _check_number("T_rate", t_rate, -math.inf, math.inf)
    j_accel = _check_number("J_accel", j_accel, -math.inf, math.inf)
    tracking = t_rate != 0.0 or j_accel != 0.0
    bound = _load_bound(fit, tracking)
    x = [t_des, j_des, t_rate, j_accel] if tracking else [t_des, j_des]
    predicted = float(predict(bound, np.array(x))[0])
    cfg = config if config is not None else (TrackingConfig() if tracking else EnvelopeConfig())
    extrapolated = not (
        cfg.t_range[0] <= t_des <= cfg.t_range[1] and cfg.j_range[0] <= j_des <= cfg.j_range[1]
    )
    out: dict[str, Any] = {
        "T": t_des,
        "J": j_des,
        "T_rate": t_rate,
        "J_accel": j_accel,
        "u_max": u_max,
        "bound": bound,
        "predicted": predicted,
        "margin": u_max - predicted,
        "inside": predicted <= u_max,
        "extrapolated": extrapolated,
    }
    if simulate:
        model = _model(cfg)
        if tracking:
            if not isinstance(cfg, TrackingConfig):
                cfg = _as_tracking(cfg)
            amp_t = abs(t_rate) / cfg.rate
            amp_j = abs(j_accel) / cfg.rate**2
            if amp_t >= t_des or amp_j >= j_des:
                raise ValueError(
                    f"at rate={cfg.rate} rad/s the peak rates need amplitudes T {amp_t:.3g}, "
                    f"J {amp_j:.3g}, which must stay below T={t_des} and J={j_des}"
                )
            cfg = dataclasses.replace(cfg, amplitude_t=amp_t, amplitude_j=amp_j)
            reference = _tracking_reference(t_des, j_des, cfg)
        else:
            reference = _regulation_reference(t_des, j_des, model.dim)
        run = _pinv_run(model, reference, cfg)
        sim = _qp_window(model, reference, cfg, run.snapshot, u_max, stop_at_infeasible=False)
        sim["settled"] = max(sim["T_rel_error_max"], sim["J_rel_error_max"]) < cfg.settle_tol
        sim["pinv_run"] = _settling(run, cfg, cfg.window_start)
        sim["window_s"] = [
            float(run.snapshot[2]),
            float(run.snapshot[2] + cfg.window_steps * cfg.dt),
        ]
        out["simulation"] = sim
    return out


# --------------------------------------------------------------------------- bench


def bench_envelope(
    config: EnvelopeConfig | None = None,
    *,
    workers: tuple[int, ...] = (1, 2),
    out: str | Path | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Wall time of the same sweep with each worker count, and the LP's share.

    Each run starts fresh (no resume). ``lp_share`` is the time spent in
    :func:`~swarm_env.allocation.min_feasible_bound` over the summed per-point run
    time (HiGHS calls inside the QP allocator during bisection are not counted);
    ``lp_share_unpruned`` estimates it had the LP been solved at every window step.
    ``pool_efficiency`` (summed per-point time over workers x wall) separates the
    pool's own overhead and load balance from other work sharing the cores, which
    the 1-minute load average before and after each run reports.

    Returns
    -------
    dict
        ``rows`` (one per worker count: wall_s, speedup), ``lp_share``,
        ``lp_share_unpruned``, ``lp_ms_per_call``, the per-phase CPU seconds.
    """
    import tempfile

    config = config if config is not None else EnvelopeConfig()
    base = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="envelope-bench-"))
    rows, last = [], None
    for w in workers:
        # The 1-minute load average before the run tells whether other work shared
        # the cores (the speed-up is only meaningful on an otherwise idle machine).
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        last = run_envelope(
            config, base / f"w{w}", workers=w, progress=progress, fresh=True, plot=False
        )
        wall = time.perf_counter() - t0
        rows.append(
            {
                "workers": w,
                "wall_s": wall,
                # Busy fraction of the workers: per-point run time (measured inside
                # the worker) over workers x wall; 1 = no idle worker, no overhead.
                "pool_efficiency": last["timing"]["cpu_s"] / (w * wall),
                "load_before": load,
                "load_after": os.getloadavg()[0],
            }
        )
    for r in rows:
        r["speedup"] = rows[0]["wall_s"] / r["wall_s"]
    assert last is not None
    tm = last["timing"]
    pts = last["points"]
    calls = sum(p["lp_calls"] for p in pts)
    per_call = tm["lp_s"] / max(calls, 1)
    unpruned = per_call * sum(p["window_steps"] for p in pts)
    return {
        "grid": config.grid,
        "points": len(pts),
        "rows": rows,
        "cpu_s": tm["cpu_s"],
        "sim_s": tm["sim_s"],
        "bisect_s": tm["bisect_s"],
        "lp_s": tm["lp_s"],
        "lp_calls": calls,
        "lp_ms_per_call": 1e3 * per_call,
        "lp_share": tm["lp_s"] / tm["cpu_s"],
        "lp_share_unpruned": unpruned / (tm["cpu_s"] - tm["lp_s"] + unpruned),
        "out": str(base),
    }


def format_bench(result: dict[str, Any]) -> str:
    """The benchmark as a small text table."""
    lines = [
        f"envelope sweep: {result['points']} points ({result['grid']}x{result['grid']})",
        "workers   wall (s)   speed-up   pool efficiency   load avg before/after",
    ]
    for r in result["rows"]:
        lines.append(
            f"{r['workers']:7d} {r['wall_s']:10.1f} {r['speedup']:10.2f}"
            f" {100 * r['pool_efficiency']:16.1f} %"
            f"   {r['load_before']:.2f} / {r['load_after']:.2f}"
        )
    lines.append(f"cores: {os.cpu_count()}")
    cpu = result["cpu_s"]
    lines += [
        f"per-point CPU time, summed: {cpu:.1f} s = pinv runs {result['sim_s']:.1f} s "
        f"+ bisection {result['bisect_s']:.1f} s + LP {result['lp_s']:.1f} s",
        f"LP (min_feasible_bound): {result['lp_calls']} calls, "
        f"{result['lp_ms_per_call']:.2f} ms/call, share {100 * result['lp_share']:.1f} % "
        f"(every window step: {100 * result['lp_share_unpruned']:.1f} %)",
    ]
    return "\n".join(lines)
