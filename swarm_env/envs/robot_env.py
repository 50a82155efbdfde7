"""``EnergeticSwarm-v0``: the ``wmr-circle`` task on six PyBullet differential-drive robots."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from swarm_env.core.references import Reference
from swarm_env.envs.base import SwarmEnvBase
from swarm_env.envs.spec import PlantStep
from swarm_env.envs.tasks import circle_task
from swarm_env.robots.model import RobotModel
from swarm_env.robots.two_loop import TwoLoop
from swarm_env.robots.world import RobotWorld
from swarm_env.scenarios.wmr_circle import WmrConfig, build_two_loop
from swarm_env.validation import check_options, positive_int

__all__ = ["EnergeticSwarmEnv"]

_MAKE_OPTIONS = (
    "render_mode",
    "action_mode",
    "residual_scale",
    "compute_min_bound",
    "reward_weights",
    "arena_radius",
    "width",
    "height",
    "config",
)


class EnergeticSwarmEnv(SwarmEnvBase):
    """Energetic swarm control of six PyBullet robots (``EnergeticSwarm-v0``).

    ## Description

    The ``wmr-circle`` scenario of :mod:`swarm_env.scenarios.wmr_circle` as an environment: six
    differential-drive robots carry the members of an energetic swarm whose center must
    follow (5 cos t, 5 sin t) m while every member feels d_i = 2 sin t N along x, with
    temperature T_des = 1 and potential J_des = 30. The agent drives the *virtual
    input* nu = (nu_c, nu_T, nu_J) of the swarm layer. One env step is one control tick
    (1/60 s) of the two-loop scheme (``build_two_loop(WmrConfig())``,
    :meth:`TwoLoop.tick`): the action's nu is held for that control period; the QP
    allocation (``B u = nu``, |u| <= 25 N before 5 s and 17 N after) gives the member
    forces, the swarm model plans the members' path over the tick, the DFL tracker
    drives the robots' wheels along it through four 240 Hz physics steps, and the
    members are re-initialised from the robots. Observations, rewards and termination
    are computed from the robots' state.

    ## Action space

    ``Box(-1, 1, (4,), float32)``; out-of-range entries are clipped to [-1, 1],
    non-finite ones raise ``ValueError``. With ``s = action_scale``:

    | index | ``action_mode="virtual"``: nu = s * a           | scale s |
    |-------|-------------------------------------------------|---------|
    | 0, 1  | center acceleration nu_c (x, y), m/s^2          | 12      |
    | 2     | temperature rate nu_T, 1/s                      | 10      |
    | 3     | potential second derivative nu_J, m^2/s^2       | 120     |

    The scales are the largest |nu| per channel that the expert (the sliding
    controller) asked over ten 30 s episodes (seeds 0-9), (10.97, 9.14, 8.30, 106),
    rounded up, one scale for both center axes
    (``benchmarks.envs.expert_nu_percentiles``). The 99.5th percentile (9.32,
    6.76, 4.78, 86.3) was tried first: clipping the rare peaks (close passes) degraded
    the expert's T regulation, see :data:`swarm_env.envs.tasks.CIRCLE_ACTION_SCALE`.
    ``action_mode="residual"``:
    nu = nu_sliding(state) + ``residual_scale`` * s * a, nu_sliding being the
    scenario's sliding controller at the current state: zero action reproduces the
    ``wmr-circle`` run tick for tick. ``residual_scale`` defaults to 0.25.

    ## Observation space

    ``Box(-10, 10, (39,), float32)``; each entry scaled as listed, non-finite values
    replaced (NaN -> 0, +-inf -> +-10), then clipped to [-10, 10]. Names:
    :attr:`observation_names`. M = 6 robots, n = 2.

    | index  | quantity                                       | unit    | divided by |
    |--------|------------------------------------------------|---------|------------|
    | 0, 1   | center error xbar - xbar_des (robots' center)   | m       | 1 m        |
    | 2, 3   | its rate vbar - xbar_des'                      | m/s     | 1 m/s      |
    | 4      | T - T_des                                      | -       | 1 (T_des*) |
    | 5      | J - J_des                                      | m^2     | 30 (J_des*)|
    | 6      | J' - J_des'                                    | m^2/s   | 30         |
    | 7, 8   | xbar_des'' (reference center acceleration)     | m/s^2   | 12         |
    | 9      | T_des' (0)                                     | 1/s     | 10         |
    | 10     | J_des'' (0)                                    | m^2/s^2 | 120        |
    | 11, 12 | cos t, sin t (phase of the circle)             | -       | -          |
    | 13     | t / 30 s (time in episode)                     | -       | -          |
    | 14     | bound in force: 10 N / U(t)                    | -       | -          |
    | 15-26  | robot positions relative to the center, (x, y) per robot | m | L = 3.16 m |
    | 27-38  | robot velocities relative to the bulk, (x, y) per robot | m/s | V = 1.41 m/s |

    ``L = sqrt(2 J_des* / M)``, ``V = sqrt(2 T_des*)``: the rms distance and relative
    speed at the targets. All scales are fixed at construction from the default
    targets T_des* = 1, J_des* = 30 (also when a reset option changes this episode's).
    Outputs (center, T, J, J') are those of the swarm model at the robots' positions
    and velocities, the state the next tick starts from.

    ## Rewards

    At the state reached by the step, with the member forces u (12 values, N) that the
    allocation gave for it::

        r = - w_center |xbar - xbar_des|^2 - w_temperature (T - T_des)^2
            - w_potential ((J - J_des) / J_des)^2 - w_effort sum_k u_k^2
            - w_saturation [max|u| = U(t)] - w_infeasible [B u != nu]
            - w_termination [terminated]

    Defaults (``reward_weights`` overrides any): center 1 (1/m^2), temperature 1,
    potential 1, effort 1e-4 (1/N^2), saturation 0.1, infeasible 1, termination 100.
    Each term is in ``info["reward_terms"]``; they sum to the reward exactly.

    ## Starting state

    ``reset(seed=s)`` draws ``WmrConfig(seed=s).initial_state(np.random.default_rng(s))``
    exactly (as ``run_wmr_circle``) from ``self.np_random``: positions uniform within
    3 m of (5, 0) at least 1 m apart, velocities (0, 5) + N(0, 1) m/s; robots start
    rolling with their members. Every reset builds a fresh :class:`RobotWorld`
    (25-40 ms, most of it connecting the physics client): re-placing the bodies
    of a stepped world leaves solver state behind and the episode then differs from a
    fresh one by ~2 cm after 300 ticks. Options (``reset(options=...)``, this
    episode only; unknown keys raise ``TypeError`` listing the valid ones): ``x``,
    ``v`` ((6, 2) arrays, m and m/s; speeds must be within the wheel limit),
    ``temperature_target``, ``potential_target`` (T_des, J_des > 0).

    ## Episode end

    Terminated when two robots come closer than 2 x body radius (center distance,
    0.5 m with the packaged robot), a robot is farther than ``arena_radius``
    (default 20 m) from the desired center, the state becomes non-finite, or two
    members coincide (``CoincidentMembersError`` is caught). ``info["termination"]``
    names the cause. Truncated by the registered ``TimeLimit`` after 1800 steps (30 s).

    ## Info

    Every step: ``t`` (s), ``temperature``, ``potential``, ``center_error`` (m),
    ``min_distance`` (m, closest robot pair), ``bound`` (N), ``nu``,
    ``allocation_status``, ``feasible``, ``allocation_residual``,
    ``min_feasible_bound`` (N, only with ``compute_min_bound=True``: the LP costs
    about 3 ms, else ``None``), ``max_abs_u`` (N), ``u_effort`` (sum u^2, N^2),
    ``saturated``, ``infeasible``, ``collision``, ``escaped``, ``termination``,
    ``robot_tracking_error`` (m, largest robot-member distance at the tick's end),
    ``wheel_saturated`` (any wheel at its speed limit), ``reward_terms``.

    ## Arguments

    ``gymnasium.make("EnergeticSwarm-v0", render_mode=None, action_mode="virtual",
    residual_scale=0.25, compute_min_bound=False, reward_weights=None,
    arena_radius=20.0, width=320, height=240, config=None)``. ``config`` is a
    :class:`~swarm_env.scenarios.wmr_circle.WmrConfig` (default ``WmrConfig()``; its seed
    and duration are not used). ``render_mode="rgb_array"`` renders the robots with TinyRenderer
    (:func:`swarm_env.output.render.render_frame`, about 20 ms at 320 x 240) with the desired
    path (grey), the desired center (white dot) and the robots' center with its recent
    path (black). Unknown keywords raise ``TypeError`` listing the valid ones; invalid
    values raise ``ValueError`` naming the argument.

    ## Version history

    * v0: initial version.
    """

    def __init__(
        self,
        *,
        render_mode: str | None = None,
        action_mode: str = "virtual",
        residual_scale: float = 0.25,
        compute_min_bound: bool = False,
        reward_weights: Mapping[str, float] | None = None,
        arena_radius: float = 20.0,
        width: int = 320,
        height: int = 240,
        config: WmrConfig | None = None,
        **unknown: Any,
    ) -> None:
        check_options("make", unknown, _MAKE_OPTIONS)
        if config is None:
            config = WmrConfig()
        elif not isinstance(config, WmrConfig):
            raise ValueError(f"config must be a WmrConfig, got {type(config).__name__}")
        self.config = config
        self.robot = RobotModel.from_urdf()
        super().__init__(
            circle_task(config),
            render_mode=render_mode,
            action_mode=action_mode,
            residual_scale=residual_scale,
            compute_min_bound=compute_min_bound,
            reward_weights=reward_weights,
            arena_radius=arena_radius,
            collision_distance=2.0 * self.robot.body_radius,
        )
        self.width = positive_int("width", width, 16)
        self.height = positive_int("height", height, 16)
        self._loop: TwoLoop | None = None
        self._stepped = False  # whether the current world has been stepped
        self._camera = None

    @property
    def client_id(self) -> int | None:
        """PyBullet client id of the current world (None before reset / after close)."""
        loop = self._loop
        return None if loop is None or loop.world.closed else loop.world.client_id

    @property
    def loop(self) -> TwoLoop | None:
        """The current episode's two-loop scheme (privileged access)."""
        return self._loop

    # ------------------------------------------------------------------ plant
    def _plant_reset(self, x: np.ndarray, v: np.ndarray, reference: Reference) -> None:
        cfg = self.config
        if self._loop is not None and self._stepped:
            self._loop.world.close()
            self._loop = None
        world = self._loop.world if self._loop is not None else None
        if world is None or world.closed:
            world = RobotWorld(cfg.num_members, physics_hz=cfg.loop.physics_hz, robot=self.robot)
        try:
            # fresh swarm simulation, allocator and tracker every episode: nothing carries over
            loop = build_two_loop(cfg, world=world)
            loop.sim.model = self._model
            loop.sim.controller = self._controller
            loop.sim.reference = reference
            loop.reset(x, v)
        except BaseException:
            world.close()
            self._loop = None
            raise
        self._loop = loop
        self._stepped = False

    def _plant_step(self) -> PlantStep:
        loop = self._loop
        assert loop is not None
        self._stepped = True
        tick = loop.tick()
        rec = tick.step
        extra = {
            "robot_tracking_error": float(tick.tracking_error.max()),
            "wheel_saturated": bool(tick.wheel_saturated.any()),
        }
        return PlantStep(
            rec.u, rec.control.nu, rec.allocation, rec.bound, rec.evaluation.effectiveness, extra
        )

    def _failed_extra(self) -> dict[str, Any]:
        return {"robot_tracking_error": 0.0, "wheel_saturated": False}

    def _plant_state(self) -> tuple[np.ndarray, np.ndarray, float]:
        loop = self._loop
        assert loop is not None
        st = loop.robot_state
        return st.position, st.velocity, loop.sim.t

    def _plant_close(self) -> None:
        if self._loop is not None:
            self._loop.world.close()
            self._loop = None

    # ------------------------------------------------------------------ render
    def _render_frame(self) -> np.ndarray:
        from swarm_env.output.render import Camera, render_frame

        if self._loop is None:
            raise RuntimeError("the environment is closed")
        if self._camera is None:
            self._camera = Camera.framing(
                (0.0, 0.0), self.task.view_radius, width=self.width, height=self.height
            )
        assert self._ev is not None and self._ref is not None
        out = self._ev.outputs
        paths: list = [(self.task.path, (150, 150, 150), 3)]
        if len(self._trail) >= 2:
            paths.append((np.array(self._trail)[:, :2], (0, 0, 0)))
        return render_frame(
            self._loop.world,
            self._camera,
            overlay={
                "t": f"{self._t:5.2f} s",
                "T": f"{out.temperature:6.3f}",
                "J": f"{out.potential:6.2f}",
            },
            paths=paths,
            markers=[(self._ref.center[:2], (255, 255, 255)), (out.center[:2], (0, 0, 0))],
        )

    def __repr__(self) -> str:
        return f"EnergeticSwarmEnv(action_mode={self.action_mode!r})"
