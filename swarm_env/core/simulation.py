"""Point-mass simulation of the controlled swarm: controller -> allocation -> model.

Integration: classical RK4 over each control period with the force ``u`` held
(zero-order hold, as a digital controller applies it) and the disturbance
``d(t)`` evaluated at the RK4 stage times. The default period of 0.01 s is far
below the closed loop's fastest time constant (about 1 / lambda = 0.5 s) and the
pair oscillation period at the equilibrium distance (several seconds), so RK4's
error is negligible next to the sliding layers; ``integrator="euler"``
(semi-implicit) is there for comparison.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from swarm_env.allocation import AllocationResult, QPAllocator, allocate
from swarm_env.core.model import SwarmEvaluation, SwarmModel
from swarm_env.core.obstacles import LANE_OPENING, CenterAhead, lane_rows, obstacle_rows
from swarm_env.core.placement import initial_state
from swarm_env.core.references import Reference
from swarm_env.core.safety import (
    SafetyConfig,
    acceleration_bounds,
    barrier_rows,
    free_acceleration,
    free_jerk,
    speed_rows,
    traction_rows,
)
from swarm_env.core.sliding import ControlOutput, SlidingController
from swarm_env.errors import InvalidTypeError, InvalidValueError

__all__ = [
    "SinusoidalDisturbance",
    "BoundSchedule",
    "SwarmSimulation",
    "StepRecord",
    "initial_state",
    "INTEGRATORS",
    "ALLOCATION_METHODS",
    "SafetyConfig",
    "rk4_step",
]

INTEGRATORS = ("rk4", "euler")
#: Up to this many forces the safety rows go to the allocation as a dense array (the
#: dual decides whether they allow ``B u = nu``, the exact working set answers); above it
#: as a sparse matrix (one elastic interior-point QP settles a tick the warm start does
#: not). Relaxed ticks go to the elastic QP either way. Measured crossover:
#: 600 point-mass ticks at 20 members 4.3 ms a tick dense against 6.7 sparse, at 30 members
#: 8.4 against 7.0, at 50 members 35 against 9.
DENSE_ROWS_BELOW = 50
ALLOCATION_METHODS = ("pinv", "qp")
#: The safe allocation's row kinds (pairs, grip, speed, fixed points, lanes) ranked above
#: the others in the relaxation: the barriers between members and to fixed points.
_BARRIER_KINDS = (0, 3)


def rk4_step(
    x: np.ndarray,
    v: np.ndarray,
    dt: float,
    a0: np.ndarray,
    acceleration: Callable[[np.ndarray, np.ndarray, float], np.ndarray],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One classical RK4 step of ``x' = v, v' = a`` with the force held over the step.

    Shared by :class:`SwarmSimulation` and the batched env, so that both integrate alike.

    Parameters
    ----------
    x, v : (..., M, n) arrays
        Positions (m) and velocities (m/s) at the step's start ``t`` (any leading axes).
    dt : float, s
    a0 : (..., M, n) array
        The acceleration at ``(x, v)`` and ``t``, m/s^2 (the first stage).
    acceleration : callable ``(x, v, tau) -> (..., M, n)``
        The acceleration at a stage state and time ``t + tau`` (``tau`` is ``dt / 2``
        twice, then ``dt``).

    Returns
    -------
    x, v : (..., M, n) arrays
        The state at ``t + dt``.
    a_end : (..., M, n) array
        The last stage's acceleration (at the Euler-predicted end state).
    """
    k1v, k1x = a0, v
    k2v = acceleration(x + dt / 2 * k1x, v + dt / 2 * k1v, dt / 2)
    k2x = v + dt / 2 * k1v
    k3v = acceleration(x + dt / 2 * k2x, v + dt / 2 * k2v, dt / 2)
    k3x = v + dt / 2 * k2v
    k4v = acceleration(x + dt * k3x, v + dt * k3v, dt)
    k4x = v + dt * k3v
    x_new = x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
    v_new = v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return x_new, v_new, k4v


@dataclass(frozen=True)
class SinusoidalDisturbance:
    """d_i(t) = amplitude sin(angular_rate t + phase) * direction, the same on every member.

    The paper gives the scalar 2.0 sin t; we apply it along ``direction``
    (unit-normalised, default the x axis) on every member. A disturbance common
    to identical members moves the center only; with heterogeneous gains it
    also excites T and J.
    """

    amplitude: float = 2.0
    angular_rate: float = 1.0
    direction: tuple[float, ...] = (1.0, 0.0)
    phase: float = 0.0

    def __post_init__(self) -> None:
        d = np.asarray(self.direction, dtype=float)
        norm = float(np.linalg.norm(d))
        if not (math.isfinite(norm) and norm > 0):
            raise InvalidValueError(
                f"direction must be a finite non-zero vector, got {self.direction}"
            )

        object.__setattr__(self, "_unit", d / norm)

    def __call__(self, t: float, num_members: int) -> np.ndarray:
        return np.tile(self.vectors(math.sin(self.angle(t))), (num_members, 1))

    def angle(self, t: float | np.ndarray) -> float | np.ndarray:
        """``angular_rate t + phase`` (rad) at ``t`` (s; a float or an array)."""
        return self.angular_rate * t + self.phase

    def vectors(self, sin: float | np.ndarray) -> np.ndarray:
        """The force on one member, N, where ``sin(angle)`` is ``sin``: (n,) for a float,
        (N, n) for an (N,) array (one time per swarm)."""
        mag = self.amplitude * np.asarray(sin)
        return mag[..., None] * self._unit


@dataclass(frozen=True)
class BoundSchedule:
    """Symmetric actuator bound |u_k| <= U(t): ``transient`` before ``switch_time``, then
    ``steady``. ``BoundSchedule(25, 17, 5.0)`` is the paper's second run."""

    transient: float = 25.0
    steady: float = 17.0
    switch_time: float = 5.0

    def __post_init__(self) -> None:
        for name in ("transient", "steady"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val > 0):
                raise InvalidValueError(f"BoundSchedule.{name} must be finite and > 0, got {val}")
        if not (math.isfinite(self.switch_time) and self.switch_time >= 0):
            raise InvalidValueError(
                f"BoundSchedule.switch_time must be >= 0, got {self.switch_time}"
            )

    def __call__(self, t: float) -> float:
        return self.transient if t < self.switch_time else self.steady


@dataclass(frozen=True)
class StepRecord:
    """What one control step computed (arrays are fresh copies).

    ``safety_rows`` is the number of pairwise barrier rows the allocation had to
    consider (0 without :class:`SafetyConfig` or when no pair was near).
    """

    t: float
    control: ControlOutput
    allocation: AllocationResult
    evaluation: SwarmEvaluation
    bound: float | None
    u: np.ndarray = field(repr=False)
    safety_rows: int = 0


class SwarmSimulation:
    """The controlled swarm model: sliding laws, allocation and integration.

    Parameters
    ----------
    model : SwarmModel
    reference : Reference
    controller : SlidingController, optional
    disturbance : callable ``(t, M) -> (M, n)``, optional
    dt : float
        Control period in seconds (default 0.01).
    integrator : {"rk4", "euler"}
    allocation : {"pinv", "qp"}
        ``"pinv"`` is eq. (32), unbounded; ``"qp"`` is eq. (33) with ``bounds``.
    bounds : BoundSchedule or float, optional
        Symmetric bound on every force component; required for ``"qp"``.
    safety : SafetyConfig, optional
        Pairwise collision barriers and acceleration limits added to the allocation
        as hard constraints of the same QP (:mod:`swarm_env.core.safety`); None (the
        default) is the paper's plain allocation.  With ``allocation="pinv"`` it is the
        minimum-norm allocation subject to those constraints only.
    """

    def __init__(
        self,
        model: SwarmModel,
        reference: Reference,
        *,
        controller: SlidingController | None = None,
        disturbance: Callable[[float, int], np.ndarray] | None = None,
        dt: float = 0.01,
        integrator: str = "rk4",
        allocation: str = "pinv",
        bounds: BoundSchedule | float | None = None,
        safety: SafetyConfig | None = None,
    ) -> None:
        if integrator not in INTEGRATORS:
            raise InvalidValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
        if allocation not in ALLOCATION_METHODS:
            raise InvalidValueError(
                f"allocation must be one of {ALLOCATION_METHODS}, got {allocation!r}"
            )
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise InvalidValueError(f"dt must be a finite number > 0 (seconds), got {dt!r}")
        if allocation == "qp" and bounds is None:
            raise InvalidValueError("allocation='qp' needs bounds (a BoundSchedule or a number)")
        if isinstance(bounds, (int, float)):
            if not (math.isfinite(bounds) and bounds > 0):
                raise InvalidValueError(f"bounds must be finite and > 0, got {bounds}")
            bounds = BoundSchedule(float(bounds), float(bounds), 0.0)
        if safety is not None and not isinstance(safety, SafetyConfig):
            raise InvalidTypeError(
                f"safety must be a SafetyConfig or None, got {type(safety).__name__}"
            )
        self.model = model
        self.reference = reference
        self.controller = controller if controller is not None else SlidingController()
        self.disturbance = disturbance
        self.dt = float(dt)
        self.integrator = integrator
        self.allocation = allocation
        self.bounds = bounds
        self.safety = safety
        #: (k, n) fixed points the members keep ``safety.distance`` from, or None.
        self.obstacles: np.ndarray | None = None
        self._ahead: CenterAhead | None = None  # the center's path ahead, for the lanes
        self._lanes_since = 0.0  # when the lanes appeared
        m, n = model.num_members, model.dim
        constrained = allocation == "qp" or safety is not None
        self._qp = QPAllocator(n + 2, n * m, block=n) if constrained else None
        self.t = 0.0
        self.x = np.zeros((m, n))
        self.v = np.zeros((m, n))
        self.end_acceleration = np.zeros((m, n))
        self._disturbance_cache: tuple[float, np.ndarray] | None = None

    # ------------------------------------------------------------------ state
    def reset(self, x: np.ndarray, v: np.ndarray, t: float = 0.0) -> None:
        """Set the member states (copied) and the time."""
        m, n = self.model.num_members, self.model.dim
        x = np.array(x, dtype=float).reshape(m, n)
        v = np.array(v, dtype=float).reshape(m, n)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(v))):
            raise InvalidValueError("initial x and v must be finite")
        self.x, self.v, self.t = x, v, float(t)

    def disturbance_at(self, t: float) -> np.ndarray | None:
        """d(t) as an (M, n) array, or None without a disturbance (the last value is
        kept: the control step and the integration's first stage ask for the same t)."""
        if self.disturbance is None:
            return None
        cached = self._disturbance_cache
        if cached is not None and cached[0] == t:
            return cached[1]
        value = self.disturbance(t, self.model.num_members)
        value.flags.writeable = False  # shared by the callers of the same t
        self._disturbance_cache = (t, value)
        return value

    # ---------------------------------------------------------------- control
    def control(self, nu: np.ndarray | None = None) -> StepRecord:
        """Evaluate the sliding laws (or use the given ``nu``) and allocate at the state."""
        ev = self.model.evaluate(self.x, self.v)
        ctrl = self.controller.compute(ev, self.reference.sample(self.t))
        if nu is not None:
            nu = np.asarray(nu, dtype=float)
            ctrl = ControlOutput(nu, ctrl.sliding, ctrl.layers, ctrl.center_error)
        bound = self.bounds(self.t) if self.bounds is not None else None
        rows = 0
        if self.safety is not None:
            res, rows = self._safe_allocation(ev, ctrl.nu, bound)
        elif self._qp is not None:
            res = self._qp.solve(ev.effectiveness, ctrl.nu, -bound, bound)
        else:
            res = allocate(ev.effectiveness, ctrl.nu, method="pinv")
        u = res.u.reshape(self.model.num_members, self.model.dim)
        return StepRecord(self.t, ctrl, res, ev, bound, u, rows)

    def _safe_allocation(
        self, ev: SwarmEvaluation, nu: np.ndarray, bound: float | None
    ) -> tuple[AllocationResult, int]:
        """The allocation with the barrier rows and acceleration limits of ``safety``."""
        model, cfg = self.model, self.safety
        assert cfg is not None and self._qp is not None
        M = model.num_members
        k = M * model.dim
        limit = np.inf if bound is None else bound
        lo, hi = np.full(k, -limit), np.full(k, limit)
        a_free = free_acceleration(
            model.gain,
            model.damping_rate,
            model.params.mass,
            self.v,
            ev.interaction,
            self.disturbance_at(self.t),
        )
        if cfg.acceleration is not None:
            lo, hi = acceleration_bounds(a_free, model.gain, cfg.acceleration, lo, hi)
        dense = k <= DENSE_ROWS_BELOW  # small swarms: dense rows cost less than sparse ones
        held = {}
        if cfg.sampled is not False:  # the forces are held over the control period
            rate = model.interaction_rate(self.x, self.v)
            jerk = free_jerk(model.gain, model.damping_rate, a_free, rate)
            held = {"hold": self.dt, "jerk_free": jerk, "damping_rate": model.damping_rate}
        found = barrier_rows(self.x, self.v, a_free, model.gain, cfg, lo, hi, dense, **held)
        pairs = 0 if found is None else found[0].shape[0]
        traction = traction_rows(self.v, a_free, model.gain, cfg, dense)
        reach = cfg.acceleration if cfg.acceleration is not None else np.inf
        if not np.isfinite(reach):  # the box's largest acceleration per axis
            reach = float(np.max(np.abs(a_free)) + model.gain.max() * limit)
        speed = speed_rows(self.v, a_free, model.gain, cfg, reach, dense)
        fixed = lanes = None
        if self.obstacles is not None:
            fixed = obstacle_rows(
                self.x, self.v, a_free, model.gain, self.obstacles, cfg, lo, hi, dense, **held
            )
            lanes = self._lane_rows(a_free, cfg, lo, hi, dense)
        found = None if found is None else (*found[:2], found[2][:, 0] * M + found[2][:, 1])
        kinds = (found, traction, speed, fixed, lanes)  # the order of _BARRIER_KINDS
        blocks = [(kind, b) for kind, b in enumerate(kinds) if b is not None]
        if not blocks:
            return self._qp.solve(ev.effectiveness, nu, lo, hi), 0
        stack = np.vstack if dense else lambda parts: sp.vstack(parts, format="csr")
        G = stack([b[0] for _, b in blocks]) if len(blocks) > 1 else blocks[0][1][0]
        h = np.concatenate([b[1] for _, b in blocks])
        ids = None
        if not dense:
            # a name per row, the same on every tick (the sparse rows' dual starts from
            # the last tick's multipliers): kind * M^2 + the row's id within its kind
            ids = np.concatenate([
                kind * M * M + (b[2] if len(b) > 2 else np.arange(b[1].shape[0]))
                for kind, b in blocks
            ])  # fmt: skip
        # the barriers (between members, and to fixed points) give way only after the
        # robots' grip and speed limits and the lanes: a slip or a speed outside 1-8 m/s
        # is recovered from, a collision is not
        ranks = np.concatenate([
            np.full(b[1].shape[0], 1.0 if kind in _BARRIER_KINDS else 0.0) for kind, b in blocks
        ])  # fmt: skip
        res = self._qp.solve(
            ev.effectiveness, nu, lo, hi, G=G, h=h, row_ids=ids, row_priorities=ranks
        )
        return res, pairs

    def _lane_rows(self, a_free, cfg, lo, hi, dense):
        """The obstacles' lanes through the swarm (:func:`~.obstacles.lane_rows`)."""
        if self._ahead is None:
            self._ahead = CenterAhead(self.reference.center, self.dt)
            self._lanes_since = self.t
        ahead = self._ahead.offsets(self.t)
        _, rate, accel = self.reference.center(self.t)
        opening = (self.t - self._lanes_since) / LANE_OPENING
        args = (self.x, self.v, a_free, self.model.gain, self.obstacles, ahead)
        return lane_rows(*args, self._ahead.times, rate, accel, cfg, opening, lo, hi, dense)

    def advance(
        self, u: np.ndarray, dt: float | None = None, *, interaction: np.ndarray | None = None
    ) -> np.ndarray:
        """Integrate the model over ``dt`` (default one control period) with ``u`` held.

        Parameters
        ----------
        u : (M, n) array, held force
        dt : float, optional, s
        interaction : (M, n) array, optional
            u_in at the current state, if already known (skips one pair sum).

        Returns
        -------
        (M, n) array
            The member accelerations at the start of the step (m/s^2), i.e. the
            member paths' second derivative that a tracker follows.  The acceleration
            at the step's end (RK4's last stage; the start value for Euler) is left in
            :attr:`end_acceleration`, so the path can be interpolated in between.
        """
        dt = self.dt if dt is None else dt
        acc = self.model.acceleration
        t, x, v = self.t, self.x, self.v
        a0 = acc(x, v, u, self.disturbance_at(t), interaction=interaction)
        if self.integrator == "euler":
            v = v + dt * a0
            x = x + dt * v
            self.end_acceleration = a0
        else:
            x, v, self.end_acceleration = rk4_step(
                x, v, dt, a0, lambda xs, vs, tau: acc(xs, vs, u, self.disturbance_at(t + tau))
            )
        self.x, self.v, self.t = x, v, t + dt
        return a0

    def step(self, nu: np.ndarray | None = None) -> StepRecord:
        """One control period: control at the current state, then integrate."""
        rec = self.control(nu)
        self.advance(rec.u, interaction=rec.evaluation.interaction)
        return rec
