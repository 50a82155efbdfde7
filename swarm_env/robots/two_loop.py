"""The two-loop scheme of Section III: swarm model outside, DFL-tracked robots inside.

Every window of length ``T_swarm`` (``window``, a whole number of control periods):

1. the controlled swarm model runs ahead of the robots over the window, one control
   tick (``1 / control_hz``) at a time, each tick's force held (zero-order hold);
   between ticks a member's planned path is the quintic Hermite interpolant of its
   position, velocity and acceleration at the tick's ends (``SwarmSimulation.advance``
   gives both accelerations);
2. each robot tracks its member's planned path with the DFL law at the tracker rate
   (``tracker_hz``, by default the physics rate), reading its own position, heading and
   velocity from the engine at every tracker step;
3. at the window's end the model's members are re-initialised from the robots'
   positions and velocities, and the next window starts.

The model does not see the robots inside a window, so the tracker's reference is a
path the robots did not shape: its PD terms work, and the gains set how closely the
robots follow.  :attr:`TickRecord.tracking_errors` is the distance between each robot
and its member's planned path after every tracker step, measured before the
re-initialisation (at a window's end the model then jumps onto the robots).

With a :class:`~swarm_env.robots.faults.FaultConfig` the scheme runs on faulty robots
(:mod:`swarm_env.robots.faults`): the tracker and the model see noisy measurements, the
wheel commands arrive late, friction and mass differ per robot, and a robot that fails is
halted and left as a fixed obstacle (a barrier row for every other member) while the
swarm goes on with the others, its task posed for the members that remain (``resize``).
Collisions, tracking errors and :attr:`TickRecord.robots` are the true state.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from swarm_env.core.neighbours import closest_distance
from swarm_env.core.references import Handover
from swarm_env.core.simulation import StepRecord, SwarmSimulation
from swarm_env.errors import CallOrderError, InvalidValueError
from swarm_env.robots.faults import DelayLine, EpisodeFaults, FaultConfig, fault_rng, noise_margin
from swarm_env.robots.tracking import DFLTracker, wheel_command
from swarm_env.validation import integer, positive_float

if TYPE_CHECKING:  # the engine is loaded by whoever builds the RobotWorld, not here
    from swarm_env.robots.world import RobotState, RobotWorld

__all__ = ["TickRecord", "TwoLoop", "TwoLoopConfig", "hermite_basis"]


@dataclass(frozen=True)
class TwoLoopConfig:
    """Rates, window and gains of the two-loop scheme.

    Parameters
    ----------
    physics_hz : int
        PyBullet rate (default 240 Hz).
    control_hz : int
        Swarm-model and sliding-controller rate; must divide ``physics_hz`` (default
        60 Hz).
    tracker_hz : int
        DFL tracker rate: a multiple of ``control_hz`` that divides ``physics_hz``
        (default 240 Hz, the physics rate: wheel commands are never held).
    window : float
        T_swarm, s: the model runs ahead of the robots for this long before it is
        re-initialised from them; a whole number (>= 1) of control periods.  The
        default 0.05 s (three ticks) was chosen by measurement (``docs/robots.md``).
    kp, kd : float
        DFL gains, 1/s^2 and 1/s (> 0): the position error obeys
        ``e'' + kd e' + kp e = 0`` (default 36 and 12: a critically damped double pole
        at 6 rad/s, three times the swarm loop's lambda = 2 rad/s).
    xi_min : float
        Singularity guard of the tracker, m/s.
    slip : float
        Traction window, m/s (>= 0): the tracker's commanded wheel-rim speed ``xi`` is
        kept within this much of the measured forward speed (default 0.03 m/s, chosen
        by measurement: ``docs/robots.md``).

    Raises
    ------
    InvalidValueError
        For a rate that is not a positive integer or does not divide as required, a
        window that is not a whole number of control periods, or a non-positive gain.
    """

    physics_hz: int = 240
    control_hz: int = 60
    tracker_hz: int = 240
    window: float = 0.05
    kp: float = 36.0
    kd: float = 12.0
    xi_min: float = 0.1
    slip: float = 0.03

    def __post_init__(self) -> None:
        for name in ("physics_hz", "control_hz", "tracker_hz"):
            integer(name, getattr(self, name), 1)
        if self.physics_hz % self.control_hz:
            raise InvalidValueError(
                f"control_hz={self.control_hz} must divide physics_hz={self.physics_hz} evenly; "
                f"allowed: divisors of {self.physics_hz}"
            )
        if self.tracker_hz % self.control_hz or self.physics_hz % self.tracker_hz:
            raise InvalidValueError(
                f"tracker_hz={self.tracker_hz} must be a multiple of control_hz="
                f"{self.control_hz} that divides physics_hz={self.physics_hz}"
            )
        window = positive_float("window", self.window)
        ticks = window * self.control_hz
        if abs(ticks - round(ticks)) > 1e-9 * max(1.0, ticks) or round(ticks) < 1:
            raise InvalidValueError(
                f"window={self.window} s must be a whole number of control periods "
                f"1/{self.control_hz} s (e.g. {1 / self.control_hz:.4g}, "
                f"{2 / self.control_hz:.4g}, {6 / self.control_hz:.4g} s)"
            )
        object.__setattr__(self, "window", window)
        for name in ("kp", "kd", "xi_min"):
            object.__setattr__(self, name, positive_float(name, getattr(self, name)))
        object.__setattr__(self, "slip", positive_float("slip", self.slip, allow_zero=True))

    @property
    def substeps(self) -> int:
        """Physics steps per control tick."""
        return self.physics_hz // self.control_hz

    @property
    def tracker_steps(self) -> int:
        """Tracker steps per control tick."""
        return self.tracker_hz // self.control_hz

    @property
    def ticks_per_window(self) -> int:
        """Control ticks per window T_swarm."""
        return int(round(self.window * self.control_hz))


def hermite_basis(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic Hermite basis at ``s`` in [0, 1] and its first two derivatives in ``s``.

    Columns multiply ``(x0, h v0, h^2 a0, h^2 a1, h v1, x1)`` for a step of length ``h``.

    Returns
    -------
    p, dp, ddp : (len(s), 6) arrays
    """
    s = np.asarray(s, dtype=float)[:, None]
    s2, s3, s4, s5 = s**2, s**3, s**4, s**5
    p = np.hstack([
        1 - 10 * s3 + 15 * s4 - 6 * s5,
        s - 6 * s3 + 8 * s4 - 3 * s5,
        0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5,
        0.5 * s3 - s4 + 0.5 * s5,
        -4 * s3 + 7 * s4 - 3 * s5,
        10 * s3 - 15 * s4 + 6 * s5,
    ])  # fmt: skip
    dp = np.hstack([
        -30 * s2 + 60 * s3 - 30 * s4,
        1 - 18 * s2 + 32 * s3 - 15 * s4,
        s - 4.5 * s2 + 6 * s3 - 2.5 * s4,
        1.5 * s2 - 4 * s3 + 2.5 * s4,
        -12 * s2 + 28 * s3 - 15 * s4,
        30 * s2 - 60 * s3 + 30 * s4,
    ])  # fmt: skip
    ddp = np.hstack([
        -60 * s + 180 * s2 - 120 * s3,
        -36 * s + 96 * s2 - 60 * s3,
        1 - 9 * s + 18 * s2 - 10 * s3,
        3 * s - 12 * s2 + 10 * s3,
        -24 * s + 84 * s2 - 60 * s3,
        60 * s - 180 * s2 + 120 * s3,
    ])  # fmt: skip
    return p, dp, ddp


@dataclass(frozen=True)
class TickRecord:
    """One control tick of the two-loop scheme.

    Attributes
    ----------
    t : float, s
        Time at the tick's start.
    step : StepRecord
        What the swarm layer computed for this tick (at the model's state).
    member_position, member_next : (N, 2) arrays, m
        The members' planned positions at the tick's start and end.
    robots, robots_next : RobotState
        The robots at the tick's start and end.
    wheel_saturated : (N,) bool array
        Robots whose wheel commands hit the speed limit at some tracker step.
    tracking_errors : (S, N) array, m
        Distance between each robot and its member's planned path after each of the
        tick's ``S`` tracker steps (before any re-initialisation).
    robot_positions : (S, N, 2) array, m
        The robots' positions after each tracker step.
    window_start : bool
        Whether the model was re-initialised from the robots at this tick's start.
    closest : float, m
        The robots' closest pair over the tick: at its start and after every physics
        step (also between tracker steps when the tracker runs slower than physics).
        Failed robots count (they are obstacles).
    active : (N',) int array or None
        The robots still running (the members of ``step``, in order), or None while all
        run. Rows of failed robots are NaN in ``member_position``, ``member_next`` and
        ``tracking_errors``.
    """

    t: float
    step: StepRecord
    member_position: np.ndarray
    member_next: np.ndarray
    robots: RobotState
    robots_next: RobotState
    wheel_saturated: np.ndarray
    tracking_errors: np.ndarray
    robot_positions: np.ndarray
    window_start: bool
    closest: float = float("inf")
    active: np.ndarray | None = None

    @property
    def tracking_error(self) -> np.ndarray:
        """(N,) distance, m, between each robot and its planned member at the tick's end."""
        return self.tracking_errors[-1]


class TwoLoop:
    """Couples a :class:`SwarmSimulation` (2-D) with a :class:`RobotWorld`.

    Parameters
    ----------
    sim : SwarmSimulation
        Its ``dt`` must equal ``1 / config.control_hz``.
    world : RobotWorld
        One robot per member, ``world.physics_hz == config.physics_hz``.
    config : TwoLoopConfig
    faults : FaultConfig, optional
        Faults of the robots, drawn at every :meth:`reset` (None or ``FaultConfig()``:
        none, and the scheme is exactly the fault-free one).
    rng : numpy.random.Generator, optional
        The faults' stream (default :func:`~swarm_env.robots.faults.fault_rng` of the
        fault seed, or fresh entropy without one).
    resize : callable ``M -> SwarmSimulation``, optional
        The task's swarm simulation posed for ``M`` members, for the members that remain
        after a failure; needed when ``faults`` has failures.
    """

    def __init__(
        self,
        sim: SwarmSimulation,
        world: RobotWorld,
        config: TwoLoopConfig,
        *,
        faults: FaultConfig | None = None,
        rng: np.random.Generator | None = None,
        resize: Callable[[int], SwarmSimulation] | None = None,
    ) -> None:
        if sim.model.dim != 2:
            raise InvalidValueError(
                f"robots move in the plane: need dim=2, got dim={sim.model.dim}"
            )
        if world.num_robots != sim.model.num_members:
            raise InvalidValueError(
                f"one robot per member: {world.num_robots} robots for "
                f"{sim.model.num_members} members"
            )
        if world.physics_hz != config.physics_hz:
            raise InvalidValueError(
                f"world.physics_hz={world.physics_hz} differs from config.physics_hz="
                f"{config.physics_hz}"
            )
        if not math.isclose(sim.dt, 1.0 / config.control_hz, rel_tol=1e-12):
            raise InvalidValueError(
                f"sim.dt={sim.dt} must be 1/control_hz = {1.0 / config.control_hz}"
            )
        self.sim, self.world, self.config = sim, world, config
        self.tracker = DFLTracker(world.num_robots, config.kp, config.kd, config.xi_min)
        steps = config.tracker_steps
        p, dp, ddp = hermite_basis(np.arange(steps + 1) / steps)
        self._basis = (p, dp / sim.dt, ddp / sim.dt**2)
        self._h = 1.0 / config.tracker_hz
        self._physics_per_track = config.physics_hz // config.tracker_hz
        self._phase = 0  # ticks done in the current window
        self._robot_state: RobotState | None = None
        self._true_state: RobotState | None = None
        self.faults = faults if faults is not None and faults.active else None
        if self.faults is not None:
            self.faults.check_run(world.num_robots, None)
            if self.faults.failures and resize is None:
                raise InvalidValueError("robot failures need resize (the task for fewer members)")
        self._rng = rng if rng is not None else fault_rng(None, getattr(faults, "seed", None))
        self._resize = resize
        self._full = (sim, self.tracker)  # the swarm of every robot (reset returns to it)
        self._base_safety = sim.safety
        self.episode: EpisodeFaults | None = None  # this episode's faults, as drawn
        self.active: np.ndarray | None = None  # running robots once one has failed
        self._pending: list[tuple[int, float]] = []
        self._obstacles: list[np.ndarray] = []
        self._delay: DelayLine | None = None

    def reset(self, x: np.ndarray, v: np.ndarray, t: float = 0.0) -> RobotState:
        """Place members and robots at ``x`` (heading along ``v``), xi at |v|; draw the
        episode's faults."""
        self.sim, self.tracker = self._full
        self.sim.reset(x, v, t)
        headings = np.arctan2(v[:, 1], v[:, 0])
        speeds = np.linalg.norm(v, axis=1)
        if self.faults is not None:
            self._start_faults(speeds)
        # robots start rolling with their members: from rest they would trail by metres
        self.world.reset(x, headings, speeds=speeds)
        self.tracker.reset(speeds)
        self._phase = 0
        self._measure()
        return self.robot_state

    def _start_faults(self, speeds: np.ndarray) -> None:
        """Draw this episode's faults and set them up (friction, mass, margin, delay)."""
        assert self.faults is not None
        world = self.world
        ep = self.episode = self.faults.draw(world.num_robots, self._rng)
        world.halted = ()  # failed robots of an earlier episode run again
        world.set_dynamics(ep.friction, ep.mass)
        self._safen(self.sim, self._base_safety)
        self.active, self._pending, self._obstacles = None, list(ep.failures), []
        self._delay = None
        if ep.actuation_delay > 0:
            rate = speeds / world.robot.wheel_radius  # the reset's wheel speeds
            self._delay = DelayLine(ep.actuation_delay, rate, rate)

    def _safen(self, sim: SwarmSimulation, base) -> None:
        """``sim``'s barriers: ``base`` with its distance widened by the margin of this
        episode's sensor noise (:func:`~swarm_env.robots.faults.noise_margin`)."""
        sigma = 0.0 if self.episode is None else self.episode.sensor_noise
        if base is not None and sigma > 0:
            base = dataclasses.replace(base, distance=base.distance + noise_margin(sigma))
        sim.safety = base

    def _measure(self) -> None:
        """Read the robots: the true state, and the state the sensors report."""
        true = self.world.measure()
        self._true_state = true
        self._robot_state = true if self.episode is None else self.episode.measure(true)

    def _fail(self, index: int) -> None:
        """Robot ``index`` stops for good; the swarm goes on with the robots still running."""
        assert self._resize is not None
        self.world.halt(index)
        self._measure()
        running = np.arange(self.world.num_robots) if self.active is None else self.active
        keep = running != index
        self.active = running[keep]
        self._obstacles.append(self.robot_state.position[index].copy())
        xi = self.tracker.xi[keep]
        t = self.sim.t
        sim = self._resize(len(self.active))
        self._safen(sim, sim.safety)
        sim.obstacles = np.array(self._obstacles)
        sim.t = t
        # the running robots' center takes over from where it is, not from the old one's
        state = self.robot_state
        out = sim.model.evaluate(state.position[self.active], state.velocity[self.active])
        ref = sim.reference
        center = Handover(
            ref.center, t, tuple(out.outputs.center), tuple(out.outputs.center_velocity)
        )
        sim.reference = dataclasses.replace(ref, center=center)
        cfg = self.config
        self.sim = sim
        self.tracker = DFLTracker(len(self.active), cfg.kp, cfg.kd, cfg.xi_min)
        self.tracker.reset(xi)
        self._phase = 0  # the new swarm starts from the robots at once

    @property
    def robot_state(self) -> RobotState:
        """Robot state at the current tick, as measured (with sensor noise, if any)."""
        if self._robot_state is None:
            raise CallOrderError("call reset() first")
        return self._robot_state

    @property
    def true_state(self) -> RobotState:
        """Robot state at the current tick, without sensor noise."""
        if self._true_state is None:
            raise CallOrderError("call reset() first")
        return self._true_state

    @property
    def window_starts(self) -> bool:
        """Whether the next tick re-initialises the model from the robots."""
        return self._phase == 0

    def next_state(self) -> tuple[np.ndarray, np.ndarray]:
        """``(x, v)`` the next tick's control step acts on, (N, 2) arrays each.

        The robots' positions and velocities when a window starts at the next tick,
        else the model's own members (which run ahead of the robots within a window).
        """
        if self.window_starts:
            st = self.robot_state
            if self.active is not None:
                return st.position[self.active], st.velocity[self.active]
            return st.position, st.velocity
        return self.sim.x, self.sim.v

    def tick(self, nu: np.ndarray | None = None) -> TickRecord:
        """Advance one control tick: plan the members' path for it, track it, step physics.

        Parameters
        ----------
        nu : (4,) array, optional
            Virtual input for this tick; ``None`` uses the simulation's controller.
        """
        while self._pending and self.sim.t >= self._pending[0][1] - 1e-9:
            self._fail(self._pending.pop(0)[0])
        state, true0, act = self.robot_state, self.true_state, self.active
        sim = self.sim
        start = self._phase == 0
        if start:  # step 3 of the scheme (for the previous window): re-initialise
            if act is None:
                sim.reset(state.position, state.velocity, sim.t)
            else:
                sim.reset(state.position[act], state.velocity[act], sim.t)
        x0, v0 = sim.x, sim.v
        rec = sim.control(nu)
        a0 = sim.advance(rec.u, interaction=rec.evaluation.interaction)
        h = sim.dt
        knots = np.stack([x0, h * v0, h * h * a0, h * h * sim.end_acceleration, h * sim.v, sim.x])
        knots = knots.reshape(6, -1)
        shape = (-1,) + x0.shape
        bp, bv, ba = self._basis
        ref_p = (bp @ knots).reshape(shape)
        ref_v = (bv @ knots).reshape(shape)
        ref_a = (ba @ knots).reshape(shape)
        steps = self.config.tracker_steps
        n_all = self.world.num_robots
        positions = np.empty((steps, n_all, 2))
        saturated = np.zeros(n_all, dtype=bool)
        seen = current = state  # as measured; current: the truth
        robot = self.world.robot
        world, tracker, h_track = self.world, self.tracker, self._h
        slip = self.config.slip
        closest = closest_distance(true0.position)
        per_track = self._physics_per_track
        between = per_track > 1
        delay = self._delay
        for s in range(steps):
            pos, head, vel = seen.position, seen.heading, seen.velocity
            if act is not None:
                pos, head, vel = pos[act], head[act], vel[act]
            # xi kept within the traction window of the measured forward speed
            v_cmd, omega = tracker.step(
                pos, head, ref_p[s], ref_v[s], ref_a[s], h_track, vel, slip=slip,
                measured_speed=True,
            )  # fmt: skip
            wheels = wheel_command(v_cmd, omega, robot)
            if wheels.saturated.any():
                # anti-windup: the integrator keeps the speed the wheels were given
                rim = 0.5 * robot.wheel_radius * (wheels.left + wheels.right)
                tracker.hold(rim, wheels.saturated)
            left, right, sat = wheels.left, wheels.right, wheels.saturated
            if act is not None:  # failed robots get nothing (their motors are off)
                left, right, sat = _spread(left, act, n_all), _spread(right, act, n_all), \
                    _spread(sat, act, n_all)  # fmt: skip
            saturated |= sat
            if delay is not None:  # each physics step gets the command given K steps before
                for k in range(per_track):
                    world.drive(*delay.push(left, right))
                    world.step(1)
                    if k < per_track - 1:
                        closest = min(closest, closest_distance(world.positions()))
            else:
                world.drive(left, right)
                if between:  # check the pairs after every physics step, not only tracked ones
                    for _ in range(per_track - 1):
                        world.step(1)
                        closest = min(closest, closest_distance(world.positions()))
                world.step(1 if between else per_track)
            self._measure()
            current, seen = self._true_state, self._robot_state
            positions[s] = current.position
            closest = min(closest, closest_distance(current.position))
        x1 = sim.x
        if act is None:
            d = positions - ref_p[1:]
            errors = np.sqrt(np.einsum("snk,snk->sn", d, d))
        else:  # the running robots against their members; NaN for the failed
            d = positions[:, act] - ref_p[1:]
            errors = np.full((steps, n_all), np.nan)
            errors[:, act] = np.sqrt(np.einsum("snk,snk->sn", d, d))
            x0, x1 = _spread(x0, act, n_all, np.nan), _spread(x1, act, n_all, np.nan)
        self._phase = (self._phase + 1) % self.config.ticks_per_window
        return TickRecord(
            rec.t, rec, x0, x1, true0, current, saturated, errors, positions, start, closest, act
        )


def _spread(values: np.ndarray, active: np.ndarray, n: int, fill: float = 0) -> np.ndarray:
    """``values`` of the running robots at their rows of an ``n``-robot array."""
    out = np.full((n,) + values.shape[1:], fill, dtype=values.dtype if fill == 0 else float)
    out[active] = values
    return out
