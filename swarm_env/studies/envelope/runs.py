"""Closed loops of the study: the unbounded transient and bounded-QP window trials.

Every run starts from an initial mill and runs the unbounded pseudo-inverse
allocation (32) through the transient, as the paper bounds only the steady phase.
A *trial* at bound U continues from the state at the window start with the bounded
QP allocation (33), ``|u_k| <= U``; U is feasible when no window step's allocation
is infeasible. A trial is the closed loop of
``SwarmSimulation(allocation="qp", bounds=BoundSchedule(inf, U, window start))``
step for step (tested); it is written out here to time the QP and to record what
the exact measurement needs.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from swarm_env.allocation import QPAllocator, min_feasible_allocation
from swarm_env.core.model import SwarmModel
from swarm_env.core.references import Reference
from swarm_env.core.simulation import SwarmSimulation
from swarm_env.core.sliding import SlidingController
from swarm_env.errors import CoincidentMembersError, InvalidValueError, SimulationError
from swarm_env.studies.envelope.config import EnvelopeConfig

__all__ = ["Snapshot", "Transient", "WindowRun", "WindowLP", "pinv_transient", "qp_window"]

# A run whose temperature exceeds this multiple of its target has diverged.
_DIVERGED = 1e3

Snapshot = tuple[np.ndarray, np.ndarray, float]


@dataclass
class WindowRun:
    """One closed loop over the steady window.

    Attributes
    ----------
    bound : float or None
        U of the trial (N); None for the unbounded pinv loop.
    feasible : bool
        No step's allocation was infeasible (and the loop did not break down).
    steps : int
        Steps run (a trial stops at its first infeasible step unless told not to).
    infeasible_steps : int
    first_infeasible_t : float or None
        s.
    settled_fraction : float
        Fraction of the steps run with T and J within ``settle_tol`` of the reference.
    T_rel_error_max, J_rel_error_max : float
        Largest relative errors of the steps run.
    min_distance : float
        Closest pair over the steps run, m.
    max_abs_u : float
        Largest force component applied, N.
    breakdown : str or None
        Why the loop stopped early other than infeasibility (members met).
    B, nu, u : arrays or None
        Per-step effectiveness (w, m, k), virtual input (w, m) and allocation (w, k)
        when recorded.
    qp_s, sim_s : float
        Seconds in the allocator, and in the whole loop.
    """

    bound: float | None
    feasible: bool = True
    steps: int = 0
    infeasible_steps: int = 0
    first_infeasible_t: float | None = None
    settled_fraction: float = 1.0
    T_rel_error_max: float = 0.0
    J_rel_error_max: float = 0.0
    min_distance: float = math.inf
    max_abs_u: float = 0.0
    breakdown: str | None = None
    B: np.ndarray | None = field(default=None, repr=False)
    nu: np.ndarray | None = field(default=None, repr=False)
    u: np.ndarray | None = field(default=None, repr=False)
    qp_s: float = 0.0
    sim_s: float = 0.0

    def summary(self) -> dict[str, object]:
        """The scalar fields, JSON-ready."""
        keys = (
            "bound",
            "feasible",
            "steps",
            "infeasible_steps",
            "first_infeasible_t",
            "settled_fraction",
            "T_rel_error_max",
            "J_rel_error_max",
            "min_distance",
            "max_abs_u",
            "breakdown",
        )
        return {k: getattr(self, k) for k in keys}


@dataclass
class Transient:
    """The unbounded run: the state at the window start and the pinv loop's window."""

    snapshot: Snapshot
    window: WindowRun
    settle_time_s: float


class _Errors:
    """Running relative T and J errors of a loop against its reference."""

    def __init__(self, tol: float) -> None:
        self.tol, self.n, self.inside = tol, 0, 0
        self.et = self.ej = 0.0

    def add(self, temperature: float, potential: float, ref_t: float, ref_j: float) -> bool:
        et = abs(temperature - ref_t) / ref_t
        ej = abs(potential - ref_j) / ref_j
        self.et, self.ej = max(self.et, et), max(self.ej, ej)
        self.n += 1
        ok = et < self.tol and ej < self.tol
        self.inside += ok
        return ok

    def write(self, run: WindowRun) -> None:
        run.T_rel_error_max, run.J_rel_error_max = self.et, self.ej
        run.settled_fraction = self.inside / self.n if self.n else 1.0


def _diverged(temperature: float, ref_t: float) -> bool:
    return not (math.isfinite(temperature) and temperature < _DIVERGED * ref_t)


def pinv_transient(
    model: SwarmModel,
    reference: Reference,
    config: EnvelopeConfig,
    x0: np.ndarray,
    v0: np.ndarray,
) -> Transient:
    """Unbounded pinv loop (32) from ``(x0, v0)`` over the whole run, window recorded.

    Raises
    ------
    RuntimeError
        The loop diverged (T beyond 1000 times its target).
    """
    sim = SwarmSimulation(
        model, reference, controller=SlidingController(config.gains), dt=config.dt
    )
    sim.reset(x0, v0)
    w0, w = config.window_start, config.window_steps
    m, k = model.dim + 2, model.dim * model.num_members
    run = WindowRun(None, B=np.empty((w, m, k)), nu=np.empty((w, m)), u=np.empty((w, k)))
    errors = _Errors(config.settle_tol)
    last_out, snapshot = 0.0, None
    t0 = time.perf_counter()
    for i in range(config.steps):
        if i == w0:
            snapshot = (sim.x.copy(), sim.v.copy(), sim.t)
        rec = sim.step()
        out, ref = rec.evaluation.outputs, reference.sample(rec.t)
        if _diverged(out.temperature, ref.temperature):
            raise SimulationError(
                f"closed loop diverged at t={rec.t:.3f} s (T={out.temperature:.3g} for "
                f"T_des={ref.temperature:.3g}); reduce dt (now {config.dt} s)"
            )
        et = abs(out.temperature - ref.temperature) / ref.temperature
        ej = abs(out.potential - ref.potential) / ref.potential
        if max(et, ej) >= config.settle_tol:
            last_out = rec.t + config.dt
        if i >= w0:
            errors.add(out.temperature, out.potential, ref.temperature, ref.potential)
            j = i - w0
            run.B[j], run.nu[j], run.u[j] = (
                rec.evaluation.effectiveness,
                rec.control.nu,
                rec.u.ravel(),
            )
            run.min_distance = min(run.min_distance, rec.evaluation.min_distance)
    run.steps = w
    run.max_abs_u = float(np.max(np.abs(run.u)))
    errors.write(run)
    run.sim_s = time.perf_counter() - t0
    assert snapshot is not None
    return Transient(snapshot, run, last_out)


def qp_window(
    model: SwarmModel,
    reference: Reference,
    config: EnvelopeConfig,
    snapshot: Snapshot,
    bound: float,
    *,
    stop_at_infeasible: bool = True,
    record: bool = False,
) -> WindowRun:
    """Bounded-QP closed loop (33) over the steady window from ``snapshot``.

    Parameters
    ----------
    model, reference, config
        The run.
    snapshot : (x, v, t)
        State at the window start.
    bound : float
        U, N (> 0).
    stop_at_infeasible : bool
        Stop at the first infeasible step (enough to decide feasibility).
    record : bool
        Keep the per-step B, nu and u (for the exact measurement).
    """
    sim = SwarmSimulation(
        model, reference, controller=SlidingController(config.gains), dt=config.dt
    )
    controller = sim.controller
    x, v, t = snapshot
    sim.reset(x, v, t)
    m, k, w = model.dim + 2, model.dim * model.num_members, config.window_steps
    qp = QPAllocator(m, k)
    run = WindowRun(float(bound))
    if record:
        run.B, run.nu, run.u = np.empty((w, m, k)), np.empty((w, m)), np.empty((w, k))
    errors = _Errors(config.settle_tol)
    lo, hi = -float(bound), float(bound)
    t_start = time.perf_counter()
    for j in range(w):
        try:
            ev = model.evaluate(sim.x, sim.v)
        except CoincidentMembersError as exc:
            run.feasible, run.breakdown = False, str(exc)
            break
        ref = reference.sample(sim.t)
        ctrl = controller.compute(ev, ref)
        t0 = time.perf_counter()
        res = qp.solve(ev.effectiveness, ctrl.nu, lo, hi)
        run.qp_s += time.perf_counter() - t0
        run.steps += 1
        out = ev.outputs
        errors.add(out.temperature, out.potential, ref.temperature, ref.potential)
        run.min_distance = min(run.min_distance, ev.min_distance)
        run.max_abs_u = max(run.max_abs_u, float(np.max(np.abs(res.u))))
        if record:
            run.B[j], run.nu[j], run.u[j] = ev.effectiveness, ctrl.nu, res.u
        if not res.feasible:
            run.infeasible_steps += 1
            if run.first_infeasible_t is None:
                run.first_infeasible_t = sim.t
            run.feasible = False
            if stop_at_infeasible:
                break
        sim.advance(res.u.reshape(model.num_members, model.dim), interaction=ev.interaction)
        if _diverged(out.temperature, ref.temperature):
            run.feasible, run.breakdown = False, f"T diverged at t={sim.t:.3f} s"
            break
    if record and run.steps < w:
        run.B, run.nu, run.u = run.B[: run.steps], run.nu[: run.steps], run.u[: run.steps]
    errors.write(run)
    run.sim_s = time.perf_counter() - t_start
    return run


class WindowLP:
    """Per-step LP values ``min_feasible_bound(B_j, nu_j)`` of a recorded window.

    Each value is computed once and the HiGHS time is kept. :meth:`maximum` is the
    exact maximum over the window with few LPs: any ``u`` with ``B u = nu`` bounds
    the LP value by ``max|u|`` (the applied allocation does, and so does a nearby
    step's LP minimiser moved onto this step's constraint, ``u_s + B^+ (nu - B u_s)``),
    so steps are visited by decreasing upper bound until it falls to the running
    maximum.
    """

    def __init__(self, run: WindowRun) -> None:
        if run.B is None or run.nu is None or run.u is None:
            raise InvalidValueError("the window was not recorded (record=True)")
        self.run = run
        self.values: dict[int, float] = {}
        self.solutions: dict[int, np.ndarray] = {}
        self.seconds = 0.0

    def __len__(self) -> int:
        return int(self.run.B.shape[0])

    def __call__(self, j: int) -> float:
        if j not in self.values:
            t0 = time.perf_counter()
            val, u = min_feasible_allocation(self.run.B[j], self.run.nu[j])
            self.seconds += time.perf_counter() - t0
            self.values[j] = float(val)
            if u is not None:
                self.solutions[j] = u
        return self.values[j]

    def samples(self, stride: int) -> np.ndarray:
        """LP values at every ``stride``-th step."""
        return np.array([self(j) for j in range(0, len(self), stride)])

    def _upper_bounds(self) -> np.ndarray:
        run = self.run
        ub = np.max(np.abs(run.u), axis=1)
        # the applied u bounds the LP value only where it met B u = nu
        miss = np.max(np.abs(np.einsum("wmk,wk->wm", run.B, run.u) - run.nu), axis=1)
        ub[miss > 1e-6 * np.maximum(1.0, np.max(np.abs(run.nu), axis=1))] = math.inf
        solved = np.array(sorted(self.solutions), dtype=int)
        if solved.size:
            j = np.arange(ub.size)
            pos = np.clip(np.searchsorted(solved, j), 1, max(solved.size - 1, 1))
            left, right = solved[pos - 1], solved[np.minimum(pos, solved.size - 1)]
            near = np.where(np.abs(j - left) <= np.abs(right - j), left, right)
            u0 = np.stack([self.solutions[int(s)] for s in near])
            B, nu = run.B, run.nu
            resid = nu - np.einsum("wmk,wk->wm", B, u0)
            cand = u0 + np.einsum("wkm,wm->wk", np.linalg.pinv(B), resid)
            err = np.max(np.abs(np.einsum("wmk,wk->wm", B, cand) - nu), axis=1)
            # a candidate whose residual shows that B lost rank is not used
            ok = err <= 1e-9 * np.maximum(1.0, np.max(np.abs(nu), axis=1))
            ub[ok] = np.minimum(ub[ok], np.max(np.abs(cand[ok]), axis=1))
        for s, val in self.values.items():
            ub[s] = val
        return ub

    def maximum(self) -> tuple[float, int]:
        """Exact maximum of the per-step LP value over the window, and its step."""
        best, arg = -math.inf, -1
        for j, val in self.values.items():
            if val > best:
                best, arg = val, j
        ub = self._upper_bounds()
        for j in np.argsort(-ub, kind="stable"):
            if ub[j] <= best:
                break
            val = self(int(j))
            if val > best:
                best, arg = val, int(j)
        return float(best), arg
