"""Settings of the envelope study: the regulation grid (37) and the tracking runs (40).

Every number the study chooses is here, with its reason; ``docs/envelope.md`` gives
the measurements behind them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from swarm_env.core.params import ControllerGains, SwarmParams
from swarm_env.errors import InvalidTypeError, InvalidValueError
from swarm_env.validation import choice, integer, number, positive_float, positive_int, value_range

__all__ = [
    "DEFAULT_DT",
    "ENVELOPE_GAINS",
    "ENVELOPE_MEMBERS",
    "PAPER_COEFFICIENTS",
    "STATISTICS",
    "EnvelopeConfig",
    "TrackingConfig",
    "grid_points",
    "tracking_cases",
]

#: The paper's fit of (37), for its unpublished parameters (compare signs, not values).
PAPER_COEFFICIENTS: dict[str, float] = {"c0": 12.0, "c1": 1.45, "c2": -0.20}

#: Members of the study's swarm. Four members on a rotating ring (a mill) share the
#: four-fold symmetry of the component-wise bound |u_k| <= U, so the bounded QP keeps
#: the ring intact; the hexagonal mill of six members does not (docs/envelope.md).
ENVELOPE_MEMBERS: int = 4

#: Control period, s. With the mill the per-step bound agrees with 0.0025 and
#: 0.00125 s within 0.2 % at the corners and the center of the grid.
DEFAULT_DT: float = 0.005

#: The package's gains except k_T = 10 (default 2): T must climb from the initial 2
#: to 20 within the transient; k_T / eps_T * dt = 0.25 keeps the discrete boundary
#: layer from chattering.
ENVELOPE_GAINS = ControllerGains(temperature_gain=10.0)

#: Statistics over the initial conditions of a point: the surface and the fits use one.
STATISTICS: tuple[str, ...] = ("worst", "median")


@dataclass(frozen=True)
class EnvelopeConfig:
    """Settings of the regulation envelope (Fig. 1, eq. 37).

    Parameters
    ----------
    grid : int
        N >= 2: N values of T times N of J.
    t_range, j_range : (float, float)
        T and J limits of the grid (paper: 5..20 each, eqs. 34-35).
    num_members : int
        M (default :data:`ENVELOPE_MEMBERS`).
    duration : float
        Simulated seconds per run (> 0). T and J settle within 3.4 s from the initial
        mill at every grid point.
    steady_fraction : float
        The steady window is the last ``steady_fraction`` of the run (0 < f < 1). The
        default 8 s run with 0.4 gives a 3.2 s window, two or more quarter turns of
        the mill (the per-step bound repeats every quarter turn) at every point.
    dt : float
        Control period, s (see :data:`DEFAULT_DT`).
    rel_tol : float
        The experimental threshold is refined until the bracket between the largest
        infeasible and the smallest feasible bound is below ``rel_tol`` times the
        latter (0 < rel_tol < 0.5).
    initial_conditions : int
        Seeded initial conditions per grid point (>= 1; the study uses 5).
    seed : int
        Seed of the first initial condition; the others are ``seed + 1``, ...
        The same seeds are used at every grid point.
    ic_temperature, ic_potential : float
        T and J of the initial mill, the same for every grid point (> 0).
    ic_noise : float
        Relative perturbation of the initial mill's radii, angles (rad) and
        velocities (0 <= noise < 0.5).
    statistic : {"worst", "median"}
        Statistic over the initial conditions that the surface, the fits and the
        check use. ``"worst"`` (the largest threshold) makes the conservative plane a
        bound for every initial condition tried.
    settle_tol : float
        T and J count as settled at a step when both are within ``settle_tol``
        (relative) of their references (0 < settle_tol < 1).
    reach_fraction : float
        A point is reached when, for every initial condition, T and J are settled at
        this fraction of the window steps of the loop at its threshold (0 < f <= 1).
    quantile : float
        Also reported: this quantile of the per-step bound along the loop (0 < q <= 1).
    lp_stride : int
        The per-step bound is sampled every ``lp_stride`` window steps for the median
        and quantile; its maximum is exact regardless (>= 1).
    verify_factors : tuple of float
        Bounds at these multiples (> 1) of a point's threshold are run for every
        initial condition: the threshold is the smallest bound feasible at itself
        and at every larger bound tried, these included.
    agreement_tol : float
        Largest relative difference between the experimental and exact threshold
        that counts as agreement (reported, not enforced).
    params : SwarmParams, optional
        Default: :class:`SwarmParams` defaults resized to ``num_members``.
    gains : ControllerGains
        Default :data:`ENVELOPE_GAINS`.
    """

    grid: int = 6
    t_range: tuple[float, float] = (5.0, 20.0)
    j_range: tuple[float, float] = (5.0, 20.0)
    num_members: int = ENVELOPE_MEMBERS
    duration: float = 8.0
    steady_fraction: float = 0.4
    dt: float = DEFAULT_DT
    rel_tol: float = 0.005
    initial_conditions: int = 5
    seed: int = 0
    ic_temperature: float = 2.0
    ic_potential: float = 12.0
    ic_noise: float = 0.1
    statistic: str = "worst"
    settle_tol: float = 0.02
    reach_fraction: float = 0.99
    quantile: float = 0.99
    lp_stride: int = 4
    verify_factors: tuple[float, ...] = (1.1, 1.35, 1.7)
    agreement_tol: float = 0.1
    params: SwarmParams | None = None
    gains: ControllerGains = field(default_factory=lambda: ENVELOPE_GAINS)

    def __post_init__(self) -> None:
        setf = object.__setattr__
        setf(self, "grid", positive_int("grid", self.grid, 2))
        setf(self, "t_range", value_range("t_range", self.t_range))
        setf(self, "j_range", value_range("j_range", self.j_range))
        setf(self, "num_members", positive_int("num_members", self.num_members, 2))
        setf(self, "duration", positive_float("duration (s)", self.duration))
        frac = number("steady_fraction", self.steady_fraction, 0.0, 1.0, lo_open=True, hi_open=True)
        setf(self, "steady_fraction", frac)
        setf(self, "dt", number("dt (s)", self.dt, 0.0, 1.0, lo_open=True))
        setf(self, "rel_tol", number("rel_tol", self.rel_tol, 0.0, 0.5, lo_open=True, hi_open=True))
        setf(
            self, "initial_conditions", positive_int("initial_conditions", self.initial_conditions)
        )
        setf(self, "seed", integer("seed", self.seed, 0))
        setf(self, "ic_temperature", positive_float("ic_temperature", self.ic_temperature))
        setf(self, "ic_potential", positive_float("ic_potential", self.ic_potential))
        setf(self, "ic_noise", number("ic_noise", self.ic_noise, 0.0, 0.5, hi_open=True))
        setf(self, "statistic", choice("statistic", self.statistic, STATISTICS))
        tol = number("settle_tol", self.settle_tol, 0.0, 1.0, lo_open=True, hi_open=True)
        setf(self, "settle_tol", tol)
        setf(
            self,
            "reach_fraction",
            number("reach_fraction", self.reach_fraction, 0, 1, lo_open=True),
        )
        setf(self, "quantile", number("quantile", self.quantile, 0.0, 1.0, lo_open=True))
        setf(self, "lp_stride", positive_int("lp_stride", self.lp_stride))
        try:
            factors = tuple(self.verify_factors)
        except TypeError:
            raise InvalidValueError(
                f"verify_factors must be a sequence of numbers > 1, got {self.verify_factors!r}"
            ) from None
        factors = tuple(
            number(f"verify_factors[{i}]", f, 1.0, lo_open=True) for i, f in enumerate(factors)
        )
        setf(self, "verify_factors", factors)
        setf(self, "agreement_tol", number("agreement_tol", self.agreement_tol, 0, 1, lo_open=True))
        if self.window_steps < 1 or self.window_start < 1:
            raise InvalidValueError(
                f"duration={self.duration} s with steady_fraction={self.steady_fraction} and "
                f"dt={self.dt} s gives {self.window_start} transient and {self.window_steps} "
                "window steps; both need >= 1"
            )
        params = self.params if self.params is not None else SwarmParams()
        if not isinstance(params, SwarmParams):
            raise InvalidTypeError(f"params must be a SwarmParams, got {type(params).__name__}")
        setf(self, "params", params.with_members(self.num_members))
        if not isinstance(self.gains, ControllerGains):
            raise InvalidTypeError(
                f"gains must be a ControllerGains, got {type(self.gains).__name__}"
            )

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

    @property
    def seeds(self) -> tuple[int, ...]:
        """Seeds of the initial conditions, the same at every grid point."""
        return tuple(range(self.seed, self.seed + self.initial_conditions))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready settings (params and gains as nested dicts)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        for name, val in out.items():
            if isinstance(val, tuple):
                out[name] = [list(v) if isinstance(v, tuple) else v for v in val]
        out["params"] = self.params.to_dict()
        out["gains"] = asdict(self.gains)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EnvelopeConfig:
        """Inverse of :meth:`to_dict` (unknown keys are ignored)."""
        data = dict(data)
        data["params"] = SwarmParams(**data["params"])
        data["gains"] = ControllerGains(**data["gains"])
        for name in ("t_range", "j_range", "verify_factors"):
            if name in data:
                data[name] = tuple(data[name])
        if "rates" in data:
            data["rates"] = tuple(tuple(r) for r in data["rates"])
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


@dataclass(frozen=True)
class TrackingConfig(EnvelopeConfig):
    """Settings of the tracking envelope (eq. 40): sinusoidal T_des and J_des.

    ``T_des = T0 + amplitude_t sin(rate_t t)`` and ``J_des = J0 + amplitude_j
    sin(rate_j t + phase_j)`` with (T0, J0) on the grid, once for every pair
    ``(rate_t, rate_j)`` of ``rates``: T_des' peaks at ``amplitude_t rate_t`` and
    J_des'' at ``amplitude_j rate_j^2``, and the pairs make those two regressors of
    (40) vary independently of each other and of (T0, J0). The default offsets
    (7..18) with amplitudes 2 keep the references themselves inside the paper's
    domain 5 <= T, J <= 20 (34)-(35). The default 16 s run with a 50 % window covers
    1.3 periods of the slowest rate.

    Parameters
    ----------
    amplitude_t, amplitude_j : float
        >= 0 and below the smallest T0 (J0), so that the references stay > 0.
    rates : tuple of (float, float)
        Angular rates (rate_t, rate_j), rad/s (> 0).
    phase_j : float
        Phase of J_des, rad.
    """

    t_range: tuple[float, float] = (7.0, 18.0)
    j_range: tuple[float, float] = (7.0, 18.0)
    duration: float = 16.0
    steady_fraction: float = 0.5
    initial_conditions: int = 1
    amplitude_t: float = 2.0
    amplitude_j: float = 2.0
    rates: tuple[tuple[float, float], ...] = ((1.0, 1.0), (2.0, 1.0), (1.0, 2.0))
    phase_j: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        setf = object.__setattr__
        setf(self, "amplitude_t", positive_float("amplitude_t", self.amplitude_t, allow_zero=True))
        setf(self, "amplitude_j", positive_float("amplitude_j", self.amplitude_j, allow_zero=True))
        try:
            rates = tuple(tuple(pair) for pair in self.rates)
        except TypeError:
            rates = ()
        if not rates or any(len(pair) != 2 for pair in rates):
            raise InvalidValueError(
                f"rates must be a non-empty sequence of (rate_t, rate_j) pairs, got {self.rates!r}"
            )
        rates = tuple(
            (
                positive_float(f"rates[{i}][0] (rad/s)", a),
                positive_float(f"rates[{i}][1] (rad/s)", b),
            )
            for i, (a, b) in enumerate(rates)
        )
        setf(self, "rates", rates)
        setf(self, "phase_j", number("phase_j (rad)", self.phase_j, -1e3, 1e3))
        if self.amplitude_t >= self.t_range[0]:
            raise InvalidValueError(
                f"amplitude_t={self.amplitude_t} must be below the smallest T offset "
                f"{self.t_range[0]} so that T_des stays > 0"
            )
        if self.amplitude_j >= self.j_range[0]:
            raise InvalidValueError(
                f"amplitude_j={self.amplitude_j} must be below the smallest J offset "
                f"{self.j_range[0]} so that J_des stays > 0"
            )


def grid_points(config: EnvelopeConfig) -> list[tuple[float, float]]:
    """The N x N operating points (T, J), T-major."""
    ts = np.linspace(*config.t_range, config.grid)
    js = np.linspace(*config.j_range, config.grid)
    return [(float(t), float(j)) for t in ts for j in js]


def tracking_cases(config: TrackingConfig) -> list[tuple[float, float, float, float]]:
    """Every (T0, J0, rate_t, rate_j) of the tracking study, grid point-major."""
    return [(t, j, a, b) for t, j in grid_points(config) for a, b in config.rates]
