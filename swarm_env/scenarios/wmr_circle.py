"""Scenario ``wmr-circle``: the paper's second run (Figs. 3-4) on PyBullet robots.

Six members tracked by six differential-drive robots; the swarm center follows
xbar_des = (5 cos t, 5 sin t) m; every member feels d_i = 2.0 sin(t) N along the
x axis; the QP allocation (33) is bounded by |u| <= 25 N before
``switch_time`` = 5 s and by |u| <= 17 N after it. Targets T_des = 1.0 and
J_des = 30.0 (the paper does not print its own): members then move about
1.4 m/s relative to the bulk motion, about 3.2 m from the center.

By default the allocation also keeps every pair of members 0.6 m apart (twice the
robots' 0.25 m footprint radius plus 0.1 m for the tracking error) with pairwise
barriers, and every member's acceleration within what the robots' tyres and motors can
follow (:data:`DEFAULT_SAFETY`, :class:`~swarm_env.core.safety.SafetyConfig`);
``safety=None`` is the paper's plain allocation.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm_env.core.model import SwarmModel
from swarm_env.core.params import ControllerGains, SwarmParams
from swarm_env.core.references import Circle, Constant, Reference
from swarm_env.core.safety import SafetyConfig
from swarm_env.core.simulation import (
    BoundSchedule,
    SinusoidalDisturbance,
    SwarmSimulation,
    initial_state,
)
from swarm_env.core.sliding import SlidingController
from swarm_env.errors import InvalidValueError
from swarm_env.robots.faults import FaultConfig, fault_rng
from swarm_env.robots.two_loop import TwoLoop, TwoLoopConfig
from swarm_env.scenarios.scaling import MemberScale
from swarm_env.validation import check_options, choice, positive_float, positive_int

__all__ = [
    "BASE_MEMBERS",
    "DEFAULT_SAFETY",
    "NO_FAULTS",
    "WmrConfig",
    "build_simulation",
    "build_two_loop",
    "safety_option",
]

#: The fault overrides of :meth:`WmrConfig.with_settings`, and the
#: :class:`~swarm_env.robots.faults.FaultConfig` field each sets.
FAULT_SETTINGS = {
    "sensor_noise": "sensor_noise", "actuation_delay": "actuation_delay",
    "friction_range": "friction_range", "mass_range": "mass_range",
    "robot_failure": "failures", "domain_randomization": "randomize", "fault_seed": "seed",
}  # fmt: skip
#: The overrides :meth:`WmrConfig.with_settings` takes (``run``, ``seeds``, the robot env).
SETTINGS = (
    "members", "seed", "duration", "window", "kp", "kd", "tracker_hz", "allocation",
    "safety", "approach_rate", "forward", *FAULT_SETTINGS,
)  # fmt: skip
ALLOCATIONS = ("safe", "plain")

#: The paper's robot count, for which J_des = 30 m^2 and the start ball's 3 m radius are
#: written; other counts pose the same task per member (:mod:`.scaling`).
BASE_MEMBERS = 6
BASE_POTENTIAL = 30.0
BASE_START_RADIUS = 3.0

#: The default safety constraints of ``wmr-circle``: pairs kept 0.6 m apart (the robots'
#: 0.5 m collision distance plus 0.1 m for the tracking error of both robots), the
#: barrier's rates 8 and 3 1/s (``b'' + 11 b' + 24 b >= 0``: from any start with
#: ``b' + 8 b >= 0``), at most 10 m/s^2 of acceleration per axis, and
#: ``|a . t| + 0.7 |a . n| <= 6 m/s^2`` along each member's motion (the robots' measured
#: grip: 5.9 m/s^2 of forward acceleration when driving straight, 0.7 m/s^2 less per m/s^2
#: of turning). Chosen on seeds 1000-1099 (``docs/robots.md``).
DEFAULT_SAFETY = SafetyConfig(
    distance=0.6, rate=3.0, approach_rate=8.0, acceleration=10.0, forward=6.0, turn_coupling=0.7,
    speed=8.0, min_speed=1.0,
)  # fmt: skip


#: No fault: the robots as built, ideal sensors and motors.
NO_FAULTS = FaultConfig()


def safety_option(safety: object) -> SafetyConfig | None:
    """The envs' ``safety`` keyword: True -> :data:`DEFAULT_SAFETY`, False -> None (the
    paper's plain allocation), a :class:`SafetyConfig` as given.

    Raises
    ------
    InvalidValueError
        For anything else.
    """
    if isinstance(safety, (bool, np.bool_)):
        return DEFAULT_SAFETY if safety else None
    if isinstance(safety, SafetyConfig):
        return safety
    raise InvalidValueError(f"safety must be True, False, a SafetyConfig or None, got {safety!r}")


@dataclass(frozen=True)
class WmrConfig:
    """The ``wmr-circle`` run; every default is the documented paper setting or our choice.

    Parameters
    ----------
    num_members : int
        Robots = members (paper: 6).
    duration : float
        Simulated seconds (30 s: almost five laps of the circle).
    seed : int
        Seeds the initial member state (positions within 3 m of (5, 0), velocities
        (0, 5) + N(0, 1) m/s, i.e. on the reference at t = 0 plus spread).
    temperature_target : float
        T_des (per member, so the same at every M).
    potential_target : float or None
        J_des; None (the default) is the six-member task's 30 m^2 posed for
        ``num_members`` (:class:`~swarm_env.scenarios.scaling.MemberScale`: 30 (M / 6)^2).
    radius, angular_rate : float
        The circle of xbar_des (5 m, 1 rad/s).
    disturbance : SinusoidalDisturbance
        2.0 sin(t) N along +x on every member.
    bounds : BoundSchedule
        +-25 N before 5 s, +-17 N after.
    loop : TwoLoopConfig
        Rates, window T_swarm and tracker gains.
    safety : SafetyConfig or None
        Barriers and acceleration limits of the allocation (default
        :data:`DEFAULT_SAFETY`); None for the paper's plain allocation (33).
    params : SwarmParams or None
        None (the default): the six-member parameters posed for ``num_members``
        (:meth:`MemberScale.params`). Parameters for another member count are posed
        the same way; parameters for ``num_members`` are used as given.
    gains : ControllerGains or None
        None (the default): the six-member gains with the potential's gain and layer
        scaled with J_des (:meth:`MemberScale.gains`).
    faults : FaultConfig
        Faults of the robots (:mod:`swarm_env.robots.faults`; default none). Failures
        must name robots of the run at times inside it.

    Use :meth:`with_members` to change ``num_members`` of a config whose targets,
    parameters and gains were defaults (``dataclasses.replace`` keeps the resolved
    values of the old member count).
    """

    num_members: int = 6
    duration: float = 30.0
    seed: int = 0
    temperature_target: float = 1.0
    potential_target: float | None = None
    radius: float = 5.0
    angular_rate: float = 1.0
    disturbance: SinusoidalDisturbance = field(default_factory=SinusoidalDisturbance)
    bounds: BoundSchedule = field(default_factory=lambda: BoundSchedule(25.0, 17.0, 5.0))
    loop: TwoLoopConfig = field(default_factory=TwoLoopConfig)
    safety: SafetyConfig | None = DEFAULT_SAFETY
    params: SwarmParams | None = None
    gains: ControllerGains | None = None
    faults: FaultConfig = NO_FAULTS

    def __post_init__(self) -> None:
        setf = object.__setattr__
        setf(self, "num_members", positive_int("num_members", self.num_members, 2))
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise InvalidValueError(f"duration must be > 0 seconds, got {self.duration}")
        tick = 1.0 / self.loop.control_hz
        if self.duration < tick * (1 - 1e-9):
            raise InvalidValueError(
                f"duration={self.duration:g} s is shorter than one control tick ({tick:.4g} s): "
                f"give a duration of at least {tick:.4g} s"
            )
        base = SwarmParams() if self.params is None else self.params
        if base.dim != 2:
            raise InvalidValueError(f"wmr-circle is planar: params.dim must be 2, got {base.dim}")
        if base.num_members != self.num_members:
            base = MemberScale(base.num_members, self.num_members).params(base)
        setf(self, "params", base)
        scale = self.scale
        if self.gains is None:
            setf(self, "gains", scale.gains(ControllerGains()))
        if self.potential_target is None:
            setf(self, "potential_target", BASE_POTENTIAL * scale.potential)
        setf(self, "potential_target", positive_float("potential_target", self.potential_target))
        if not isinstance(self.faults, FaultConfig):
            raise InvalidValueError(f"faults must be a FaultConfig, got {self.faults!r}")
        self.faults.check_run(self.num_members, self.duration)

    @property
    def scale(self) -> MemberScale:
        """The six-member task posed for ``num_members``."""
        return MemberScale(BASE_MEMBERS, self.num_members)

    def with_members(self, num_members: int) -> WmrConfig:
        """This run at ``num_members`` members, the task posed per member (targets,
        parameters and gains that were defaults are derived again)."""
        scale = MemberScale(self.num_members, num_members)
        default_gains = self.gains == self.scale.gains(ControllerGains())
        return dataclasses.replace(
            self,
            num_members=num_members,
            potential_target=self.potential_target * scale.potential,
            params=scale.params(self.params),
            gains=None if default_gains else scale.gains(self.gains),
        )

    @property
    def view_radius(self) -> float:
        """Half-width (m) of the ground the overview camera frames: the circle plus the
        swarm's spread at its target (1.5 rms radii, at least 4.5 m)."""
        rms = math.sqrt(2.0 * self.potential_target / float(self.params.potential_weights.sum()))
        return self.radius + max(4.5, 1.5 * rms)

    def envelope(self) -> dict[str, float | bool]:
        """Whether the design point lies inside the operational envelope, before a run.

        The least infinity-norm LP (:func:`~swarm_env.allocation.min_feasible_bound`) is
        solved for the sliding laws' ``nu`` at the seeded start and at the start posed at
        the targets (positions scaled about the center so that J = J_des, velocities
        about the mean so that T = T_des). A bound below either value cannot meet
        ``B u = nu`` there: the allocation will relax it (the safety rows stay hard).

        Returns
        -------
        dict
            ``min_bound_start``, ``min_bound_target`` (N), ``outside_start`` (the
            transient bound is below the start's), ``outside_target`` (the steady bound
            is below the target's).
        """
        from swarm_env.allocation import min_feasible_bound

        model = SwarmModel(self.params)
        controller = SlidingController(self.gains)
        ref = self.reference
        x, v = self.initial_state(np.random.default_rng(self.seed))
        ev = model.evaluate(x, v)
        start = min_feasible_bound(ev.effectiveness, controller.compute(ev, ref.sample(0)).nu)
        out = ev.outputs
        xt = out.center + (x - out.center) * math.sqrt(self.potential_target / out.potential)
        vbar = v.mean(axis=0)
        vt = vbar + (v - vbar) * math.sqrt(self.temperature_target / out.temperature)
        evt = model.evaluate(xt, vt)
        target = min_feasible_bound(evt.effectiveness, controller.compute(evt, ref.sample(0)).nu)
        return {
            "min_bound_start": float(start),
            "min_bound_target": float(target),
            "outside_start": bool(start > self.bounds.transient),
            "outside_target": bool(target > self.bounds.steady),
        }

    def with_settings(self, **settings: Any) -> WmrConfig:
        """This run with the user-facing overrides of ``run``, ``seeds`` and the robot env.

        Parameters
        ----------
        **settings
            ``members`` (posed per member, :meth:`with_members`), ``seed``,
            ``duration`` (s), the two-loop scheme's ``window`` (s), ``kp``, ``kd`` and
            ``tracker_hz``, ``allocation`` (``"safe"`` or ``"plain"``), ``safety``
            (True, False or a :class:`SafetyConfig`), and the safe allocation's
            ``approach_rate`` (1/s) and ``forward`` (m/s^2, 0 for none); the faults
            (:class:`~swarm_env.robots.faults.FaultConfig`) ``sensor_noise`` (m),
            ``actuation_delay`` (physics steps), ``friction_range`` and ``mass_range``
            (``(lo, hi)`` or ``"LO,HI"``), ``robot_failure`` (``"I@T"``, ``(I, T)`` or a
            list of either), ``domain_randomization`` (bool) and ``fault_seed``. None
            values are ignored.

        Raises
        ------
        UnknownOptionError
            For any other name.
        InvalidValueError
            For a value out of range.
        """
        given = {k: v for k, v in settings.items() if v is not None}
        check_options("wmr-circle settings", given, SETTINGS)
        config = self
        if "members" in given:
            config = config.with_members(positive_int("members", given["members"], 2))
        changes: dict[str, Any] = {}
        loop = {k: given[k] for k in ("window", "kp", "kd", "tracker_hz") if k in given}
        if loop:
            changes["loop"] = dataclasses.replace(config.loop, **loop)
        for key in ("seed", "duration"):
            if key in given:
                changes[key] = given[key]
        if "allocation" in given:
            choice("allocation", given["allocation"], ALLOCATIONS)
            changes["safety"] = DEFAULT_SAFETY if given["allocation"] == "safe" else None
        if "safety" in given:
            changes["safety"] = safety_option(given["safety"])
        tweaks = {k: given[k] for k in ("approach_rate", "forward") if k in given}
        if tweaks:
            base = changes.get("safety", config.safety)
            if base is None:
                raise InvalidValueError(
                    f"{sorted(tweaks)} tune the safe allocation; not with allocation='plain'"
                )
            tweaks["forward"] = tweaks.get("forward", base.forward) or None  # 0: no grip rows
            changes["safety"] = dataclasses.replace(base, **tweaks)
        faults = {FAULT_SETTINGS[k]: given[k] for k in FAULT_SETTINGS if k in given}
        if faults:
            changes["faults"] = dataclasses.replace(config.faults, **faults)
        return dataclasses.replace(config, **changes) if changes else config

    def fault_rng(self) -> np.random.Generator:
        """The faults' random stream of this run (its fault seed, else its seed), apart
        from the start placement's (:func:`~swarm_env.robots.faults.fault_rng`)."""
        return fault_rng(self.seed, self.faults.seed)

    @property
    def start_radius(self) -> float:
        """Radius (m) of the start ball: 3 m for six members, grown with the room per
        member (:attr:`MemberScale.length`)."""
        return BASE_START_RADIUS * self.scale.length

    @property
    def reference(self) -> Reference:
        """xbar_des on the circle, constant T_des and J_des."""
        return Reference(
            Circle(self.radius, self.angular_rate),
            Constant(self.temperature_target),
            Constant(self.potential_target),
        )

    def initial_state(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Members around the reference's start point, moving with it, in the safe set.

        Every pair starts 1 m apart or more, within :attr:`start_radius` of the start
        point, and inside the safe set of the default barrier (``b' + alpha b >= 0``,
        :data:`DEFAULT_SAFETY`; see
        :func:`~swarm_env.core.placement.initial_state`), whatever the allocation, so
        the safe and the plain allocation start from the same states. A start outside it
        can have a pair closing faster than the robots' tyres can brake.
        """
        pos, vel, _ = self.reference.center(0.0)
        barrier = self.safety or DEFAULT_SAFETY
        return initial_state(
            self.num_members, 2, rng, radius=self.start_radius, min_distance=1.0, center=pos,
            velocity=vel,
            barrier=(barrier.distance, barrier.first_rate),
        )  # fmt: skip


@dataclass(frozen=True)
class ResizedTask:
    """``M -> SwarmSimulation``: the run's task posed for the ``M`` members that remain
    after a failure (:meth:`WmrConfig.with_members`: J_des, parameters and gains per
    member), without its faults (the two-loop scheme keeps those)."""

    config: WmrConfig

    def __call__(self, num_members: int) -> SwarmSimulation:
        config = dataclasses.replace(self.config, faults=NO_FAULTS)
        return build_simulation(config.with_members(num_members))


def build_two_loop(
    config: WmrConfig, world=None, *, rng: np.random.Generator | None = None
) -> TwoLoop:
    """The swarm simulation, robot world and tracker of ``config`` (world created if None).

    ``rng`` is the faults' stream (default :meth:`WmrConfig.fault_rng`); it is not used
    without faults.

    Raises
    ------
    InvalidValueError
        If the safety distance does not exceed the robots' collision distance (twice
        their footprint radius): the barrier would then allow collisions.
    """
    from swarm_env.robots.world import RobotWorld

    if world is None:
        world = RobotWorld(config.num_members, physics_hz=config.loop.physics_hz)
    if config.safety is not None and config.safety.distance <= 2 * world.robot.body_radius:
        world.close()
        raise InvalidValueError(
            f"safety.distance={config.safety.distance} m must exceed the robots' collision "
            f"distance 2 x {world.robot.body_radius} m (plus a margin for tracking errors)"
        )
    if config.safety is not None and config.safety.sampled is None:
        # the robots' D keeps 0.1 m for tracking errors: the instant's barrier (the hold's
        # drift is about 0.1 mm; docs/robustness.md has what the hold did to a failure)
        config = dataclasses.replace(
            config, safety=dataclasses.replace(config.safety, sampled=False)
        )
    if not config.faults.active:
        return TwoLoop(build_simulation(config), world, config.loop)
    return TwoLoop(
        build_simulation(config), world, config.loop, faults=config.faults,
        rng=config.fault_rng() if rng is None else rng, resize=ResizedTask(config),
    )  # fmt: skip


def build_simulation(config: WmrConfig) -> SwarmSimulation:
    """The swarm model's closed loop of ``config`` (sliding laws, bounded and safe
    allocation, disturbance) at the control rate, not yet reset."""
    return SwarmSimulation(
        SwarmModel(config.params),
        config.reference,
        controller=SlidingController(config.gains),
        disturbance=config.disturbance,
        dt=1.0 / config.loop.control_hz,
        allocation="qp",
        bounds=config.bounds,
        safety=config.safety,
    )
