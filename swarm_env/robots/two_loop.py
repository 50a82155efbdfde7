"""The two-loop scheme of Section III: swarm model outside, DFL-tracked robots inside.

Each window of length ``T_swarm``:

1. the controlled swarm model is simulated over the window (control period
   ``1 / control_hz``), giving every member's path: position, velocity and
   acceleration at each control tick;
2. each robot tracks its member's path with the DFL law at the same ticks, its
   wheel commands held over ``physics_hz / control_hz`` physics steps;
3. the model's members are re-initialised from the robots' positions and
   velocities, and the next window starts.

The control rate defaults to 60 Hz (four 240 Hz physics steps per tick): the
tracker's bandwidth (double pole at 4 rad/s) is far below it, and holding wheel
commands over substeps is what keeps the Python API overhead of PyBullet below
the physics cost (see the benchmark).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from swarm_env.core.simulation import StepRecord, SwarmSimulation
from swarm_env.robots.tracking import DFLTracker

if TYPE_CHECKING:  # the engine is loaded by whoever builds the RobotWorld, not here
    from swarm_env.robots.world import RobotState, RobotWorld

__all__ = ["TwoLoopConfig", "TwoLoop", "TickRecord"]


@dataclass(frozen=True)
class TwoLoopConfig:
    """Rates and gains of the two-loop scheme.

    Parameters
    ----------
    physics_hz : int
        PyBullet rate (default 240 Hz).
    control_hz : int
        Swarm-model and tracker rate; must divide ``physics_hz`` (default 60 Hz).
    window : float
        T_swarm, s, the re-initialisation period; a multiple of the control
        period. Default one control period (1/60 s): the model is re-initialised
        from the robots at every tick. Longer windows let the model run open-loop
        ahead of the robots; at 0.1 s one seed in five of ``wmr-circle`` loses the
        swarm when a close pair's repulsion asks more acceleration than the wheels
        give (README, "Choices").
    kp, kd : float
        DFL tracker gains (default 16 and 8: a critically damped double pole at 4 rad/s,
        faster than the swarm loop's lambda = 2 rad/s, as Section III asks of the inner loop).
    xi_min : float
        Singularity guard of the tracker, m/s.
    """

    physics_hz: int = 240
    control_hz: int = 60
    window: float = 1.0 / 60.0
    kp: float = 16.0
    kd: float = 8.0
    xi_min: float = 0.1

    def __post_init__(self) -> None:
        for name in ("physics_hz", "control_hz"):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, int) or val < 1:
                raise ValueError(f"{name} must be a positive integer (Hz), got {val!r}")
        if self.physics_hz % self.control_hz:
            raise ValueError(
                f"control_hz={self.control_hz} must divide physics_hz={self.physics_hz} evenly; "
                f"allowed: divisors of {self.physics_hz}"
            )
        ticks = self.window * self.control_hz
        if not (self.window > 0 and abs(ticks - round(ticks)) < 1e-9 and round(ticks) >= 1):
            raise ValueError(
                f"window={self.window} s must be a positive multiple of the control period "
                f"1/{self.control_hz} s"
            )

    @property
    def substeps(self) -> int:
        """Physics steps per control tick."""
        return self.physics_hz // self.control_hz

    @property
    def ticks_per_window(self) -> int:
        """Control ticks per window T_swarm."""
        return int(round(self.window * self.control_hz))


@dataclass(frozen=True)
class TickRecord:
    """One control tick of the two-loop scheme."""

    t: float
    step: StepRecord  # what the swarm layer computed for this tick
    member_position: np.ndarray  # (N, 2) the tracked reference at the tick's start
    member_next: np.ndarray  # (N, 2) the member positions the model reaches at the tick's end
    robots: RobotState  # robot state at the start of the tick
    robots_next: RobotState  # robot state at the end of the tick
    wheel_saturated: np.ndarray  # (N,) bool

    @property
    def tracking_error(self) -> np.ndarray:
        """(N,) distance, m, between each robot and its member at the tick's end."""
        return np.linalg.norm(self.robots_next.position - self.member_next, axis=1)


class TwoLoop:
    """Couples a :class:`SwarmSimulation` (2-D) with a :class:`RobotWorld`.

    Parameters
    ----------
    sim : SwarmSimulation
        Its ``dt`` must equal ``1 / config.control_hz``.
    world : RobotWorld
        One robot per member, ``world.physics_hz == config.physics_hz``.
    config : TwoLoopConfig
    """

    def __init__(self, sim: SwarmSimulation, world: RobotWorld, config: TwoLoopConfig) -> None:
        if sim.model.dim != 2:
            raise ValueError(f"robots move in the plane: need dim=2, got dim={sim.model.dim}")
        if world.num_robots != sim.model.num_members:
            raise ValueError(
                f"one robot per member: {world.num_robots} robots for "
                f"{sim.model.num_members} members"
            )
        if world.physics_hz != config.physics_hz:
            raise ValueError(
                f"world.physics_hz={world.physics_hz} differs from config.physics_hz="
                f"{config.physics_hz}"
            )
        if not math.isclose(sim.dt, 1.0 / config.control_hz, rel_tol=1e-12):
            raise ValueError(f"sim.dt={sim.dt} must be 1/control_hz = {1.0 / config.control_hz}")
        world.substeps(1.0 / config.control_hz)  # raises if not an integer multiple
        self.sim, self.world, self.config = sim, world, config
        self.tracker = DFLTracker(world.num_robots, config.kp, config.kd, config.xi_min)
        self._path: list[tuple[StepRecord, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._robot_state: RobotState | None = None

    def reset(self, x: np.ndarray, v: np.ndarray, t: float = 0.0) -> RobotState:
        """Place members and robots at ``x`` (heading along ``v``), xi at |v|."""
        self.sim.reset(x, v, t)
        headings = np.arctan2(v[:, 1], v[:, 0])
        speeds = np.linalg.norm(v, axis=1)
        # robots start rolling with their members: from rest they would trail by metres
        self.world.reset(x, headings, speeds=speeds)
        self.tracker.reset(speeds)
        self._path = []
        self._robot_state = self.world.state()
        return self._robot_state

    @property
    def robot_state(self) -> RobotState:
        """Robot state at the current tick."""
        if self._robot_state is None:
            raise RuntimeError("call reset() first")
        return self._robot_state

    def _plan_window(self, nu: np.ndarray | None) -> None:
        """Step 1: simulate the swarm model over one window, store the member paths."""
        sim = self.sim
        for _ in range(self.config.ticks_per_window):
            x, v = sim.x, sim.v
            rec = sim.control(nu)
            acc = sim.advance(rec.u, interaction=rec.evaluation.interaction)
            self._path.append((rec, x, v, acc, sim.x))

    def tick(self, nu: np.ndarray | None = None) -> TickRecord:
        """Advance one control tick (planning a new window when the last one is used up).

        Parameters
        ----------
        nu : (4,) array, optional
            Virtual input to hold for a window planned at this tick; ``None`` uses the
            sliding controller. (A window is planned only when the previous one ends:
            with ``window == 1 / control_hz`` every tick takes a fresh ``nu``.)
        """
        if not self._path:
            if self._robot_state is None:
                raise RuntimeError("call reset() first")
            # step 3 of the scheme: members re-initialised from the robots
            st = self._robot_state
            self.sim.reset(st.position, st.velocity, self.sim.t)
            self._plan_window(nu)
        rec, xr, vr, ar, x_next = self._path.pop(0)
        state = self.robot_state
        c, s = np.cos(state.heading), np.sin(state.heading)
        forward = state.velocity[:, 0] * c + state.velocity[:, 1] * s
        v_cmd, omega = self.tracker.command(
            state.position,
            state.heading,
            xr,
            vr,
            ar,
            1.0 / self.config.control_hz,
            velocity=state.velocity,
            speed=forward,
        )
        wheels = self.tracker.wheel_speeds(v_cmd, omega, self.world.robot)
        self.world.set_wheel_speeds(wheels.left, wheels.right)
        self.world.step(self.config.substeps)
        self._robot_state = self.world.state()
        return TickRecord(rec.t, rec, xr, x_next, state, self._robot_state, wheels.saturated)
