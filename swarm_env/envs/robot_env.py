"""``EnergeticSwarm-v0``: the ``wmr-circle`` task on six PyBullet differential-drive robots."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from swarm_env.core.references import Reference
from swarm_env.core.safety import SafetyConfig
from swarm_env.envs.base import SwarmEnvBase
from swarm_env.envs.spec import CONTROL_HZ, RENDER_MODES, PlantStep
from swarm_env.envs.tasks import circle_task
from swarm_env.errors import CallOrderError, InvalidValueError
from swarm_env.robots.faults import fault_rng
from swarm_env.robots.model import RobotModel
from swarm_env.robots.two_loop import TwoLoop
from swarm_env.robots.world import RobotWorld
from swarm_env.scenarios.wmr_circle import WmrConfig, build_two_loop
from swarm_env.validation import check_options, choice, positive_int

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
    "camera",
    "config",
    "num_members",
    "window",
    "kp",
    "kd",
    "tracker_hz",
    "safety",
    "sensor_noise",
    "actuation_delay",
    "friction_range",
    "mass_range",
    "domain_randomization",
    "fault_seed",
    "robot_failure",
)
_CAMERAS = ("follow", "overview")


class EnergeticSwarmEnv(SwarmEnvBase):
    """Energetic swarm control of six PyBullet robots (``EnergeticSwarm-v0``).

    ## Description

    The ``wmr-circle`` scenario of :mod:`swarm_env.scenarios.wmr_circle` as an environment: six
    differential-drive robots carry the members of an energetic swarm whose center must
    follow (5 cos t, 5 sin t) m while every member feels d_i = 2 sin t N along x, with
    temperature T_des = 1 and potential J_des = 30. The agent drives the *virtual
    input* nu = (nu_c, nu_T, nu_J) of the swarm layer. One env step is one control tick
    (1/60 s) of the two-loop scheme (:class:`~swarm_env.robots.two_loop.TwoLoop`): the
    action's nu goes to the allocation (|u| <= 25 N before 5 s, 17 N after; with the
    default ``safety`` also pairwise collision barriers and acceleration limits), the
    swarm model advances one tick, and the DFL tracker drives the wheels along the
    members' planned path at 240 Hz. Every ``window`` seconds (default 0.05 s, three
    steps) the model's members are re-initialised from the robots; in between the model
    runs ahead of them.

    ## Action space

    ``Box(-1, 1, (4,), float32)``; out-of-range entries are clipped to [-1, 1],
    non-finite ones raise ``ValueError``. With ``s = action_scale``:

    | index | ``action_mode="virtual"``: nu = s * a           | scale s |
    |-------|-------------------------------------------------|---------|
    | 0, 1  | center acceleration nu_c (x, y), m/s^2          | 12      |
    | 2     | temperature rate nu_T, 1/s                      | 10      |
    | 3     | potential second derivative nu_J, m^2/s^2       | 120     |

    See :data:`swarm_env.envs.tasks.CIRCLE_ACTION_SCALE` for how the scales were
    measured. ``action_mode="residual"``: nu = nu_sliding(state) + ``residual_scale`` * s
    * a, nu_sliding being the scenario's sliding controller at the current state: zero
    action reproduces the ``wmr-circle`` run tick for tick.

    ## Observation space

    :mod:`swarm_env.envs.observation` (shared with the point-mass env). The state it
    describes is the one the next control tick acts on: the robots' positions and
    velocities when a window starts, the swarm model's members (running ahead of the
    robots) inside a window. The robots' own measurements are in ``info``.

    ## Rewards

    :class:`~swarm_env.envs.base.SwarmEnvBase`; each term is in ``info["reward_terms"]``
    and they sum to the reward.

    ## Starting state

    ``reset(seed=s)`` draws ``WmrConfig(seed=s).initial_state(np.random.default_rng(s))``
    exactly (as ``run_wmr_circle``) from ``self.np_random``: positions uniform within
    3 m of (5, 0) at least 1 m apart, velocities (0, 5) + N(0, 1) m/s; robots start
    rolling with their members. A reset after steps builds a new physics world (with
    ``render_mode="human"`` the same world is returned to its initial engine state,
    :meth:`RobotWorld.restart`, keeping the GUI window), so every episode steps exactly
    like one in a new env. Options (``reset(options=...)``): ``x``, ``v``,
    ``temperature_target``, ``potential_target``.

    ## Episode end

    Terminated when two members come closer than 2 x body radius (0.5 m with the
    packaged robot), a member is farther than ``arena_radius`` (default: the task's,
    20 m for six robots) from the
    desired center, the state becomes non-finite, or two members coincide.
    ``info["termination"]`` names the cause; ``info["robot_collision"]`` reports robots
    (not members) closer than 0.5 m at any tracker step of the tick. Truncated by the
    registered ``TimeLimit`` after 1800 steps (30 s).

    ## Info

    Besides the base entries: ``robot_tracking_error`` (m, largest robot-to-planned-path
    distance over the tick's tracker steps), ``robot_min_distance`` (m, closest robot
    pair over the tick), ``robot_collision``, ``wheel_saturated`` (any wheel at its speed
    limit), ``window_start`` (the model was re-initialised from the robots at this
    tick), ``safety_rows`` (barrier rows the allocation considered).

    ## Arguments

    ``gymnasium.make("EnergeticSwarm-v0", render_mode=None, action_mode="virtual",
    residual_scale=0.25, compute_min_bound=False, reward_weights=None,
    arena_radius=None, width=320, height=240, camera="follow", config=None,
    num_members=None, window=None, kp=None, kd=None, tracker_hz=None, safety=None,
    sensor_noise=None, actuation_delay=None, friction_range=None, mass_range=None,
    domain_randomization=None, fault_seed=None)``.

    * ``config``: a :class:`~swarm_env.scenarios.wmr_circle.WmrConfig` (default
      ``WmrConfig()``; its seed and duration are not used).
    * ``num_members``: robots (default ``config.num_members``, 6); the task is posed per
      member (:meth:`WmrConfig.with_members`), as ``run wmr-circle --members M``.
    * ``window`` (s), ``kp``, ``kd``, ``tracker_hz`` override ``config.loop``
      (:class:`~swarm_env.robots.two_loop.TwoLoopConfig`: a window that is not a whole
      number of control periods or a non-positive gain raises ``ValueError``).
    * ``sensor_noise`` (m, m/s), ``actuation_delay`` (physics steps), ``friction_range``
      and ``mass_range`` (per-robot factors ``(lo, hi)``), ``domain_randomization`` (the
      preset drawn per episode) and ``fault_seed``: the robots' faults, as for
      ``run wmr-circle`` (:mod:`swarm_env.robots.faults`, ``docs/robustness.md``), drawn
      at every reset from their own stream (``reset(seed=s)`` seeds it with ``s``, or
      with ``fault_seed``); the observation then holds the measured robot states.
      ``robot_failure`` is refused: it would change the number of members mid-episode.
    * ``safety``: True for the default barriers and limits
      (:data:`~swarm_env.scenarios.wmr_circle.DEFAULT_SAFETY`), False for the paper's
      plain allocation, or a :class:`~swarm_env.core.safety.SafetyConfig`; None keeps
      ``config.safety``.
    * ``render_mode="rgb_array"``: :meth:`render` returns a TinyRenderer frame of
      ``width`` x ``height`` through the ``camera`` preset (``"follow"``: an oblique
      view following the swarm; ``"overview"``: top-down over the whole path), with the
      desired path, the robots' trails, the desired center (white) and the robots'
      center (black). ``render_mode="human"`` opens PyBullet's GUI window (needs a
      display, e.g. ``xvfb-run``), steps in real time and points the GUI camera at the
      swarm; :meth:`render` then returns None.

    Unknown keywords raise ``TypeError`` listing the valid ones.

    ## Copies

    ``copy.deepcopy(env)`` and ``pickle`` give an env with its own physics world, restored
    from the original's full engine state: it steps exactly like the original. A
    ``render_mode="human"`` env refuses (``TypeError``): PyBullet allows one GUI window.

    ## Version history

    * v0: initial version.
    """

    metadata = {"render_modes": [*RENDER_MODES, "human"], "render_fps": CONTROL_HZ}

    def __init__(
        self,
        *,
        render_mode: str | None = None,
        action_mode: str = "virtual",
        residual_scale: float = 0.25,
        compute_min_bound: bool = False,
        reward_weights: Mapping[str, float] | None = None,
        arena_radius: float | None = None,
        width: int = 320,
        height: int = 240,
        camera: str = "follow",
        config: WmrConfig | None = None,
        num_members: int | None = None,
        window: float | None = None,
        kp: float | None = None,
        kd: float | None = None,
        tracker_hz: int | None = None,
        safety: bool | SafetyConfig | None = None,
        sensor_noise: float | None = None,
        actuation_delay: int | None = None,
        friction_range: Any = None,
        mass_range: Any = None,
        domain_randomization: bool | None = None,
        fault_seed: int | None = None,
        robot_failure: Any = None,
        **unknown: Any,
    ) -> None:
        check_options("make", unknown, _MAKE_OPTIONS)
        if config is None:
            config = WmrConfig()
        elif not isinstance(config, WmrConfig):
            raise InvalidValueError(f"config must be a WmrConfig, got {type(config).__name__}")
        if num_members is not None:
            config = config.with_members(positive_int("num_members", num_members, 2))
        self.config = config.with_settings(
            window=window, kp=kp, kd=kd, tracker_hz=tracker_hz, safety=safety,
            sensor_noise=sensor_noise, actuation_delay=actuation_delay,
            friction_range=friction_range, mass_range=mass_range,
            domain_randomization=domain_randomization, fault_seed=fault_seed,
            robot_failure=robot_failure,
        )  # fmt: skip
        if self.config.faults.failures:
            raise InvalidValueError(
                f"robot_failure={robot_failure!r}: a failure changes the number of members "
                "during the episode, and the env's observation and action keep M members; "
                "use `energetic-swarm run wmr-circle --fail I@T` (or `seeds`) for failures"
            )
        self._fault_rng: np.random.Generator | None = None
        self.robot = RobotModel.from_urdf()
        if render_mode is not None:
            choice("render_mode", render_mode, self.metadata["render_modes"])
        task = circle_task(self.config)
        super().__init__(
            task,
            render_mode=None if render_mode == "human" else render_mode,
            action_mode=action_mode,
            residual_scale=residual_scale,
            compute_min_bound=compute_min_bound,
            reward_weights=reward_weights,
            arena_radius=task.arena_radius if arena_radius is None else arena_radius,
            collision_distance=2.0 * self.robot.body_radius,
        )
        self.render_mode = render_mode
        self.width = positive_int("width", width, 16)
        self.height = positive_int("height", height, 16)
        self.camera = choice("camera", camera, _CAMERAS)
        self._world: RobotWorld | None = None
        self._loop: TwoLoop | None = None
        self._stepped = False  # whether the current world has been stepped
        self._tails: list[np.ndarray] = []
        self._wall: float | None = None  # wall clock of the last human-mode frame

    @property
    def client_id(self) -> int | None:
        """PyBullet client id of the current world (None before reset / after close)."""
        world = self._world
        return None if world is None or world.closed else world.client_id

    @property
    def loop(self) -> TwoLoop | None:
        """The current episode's two-loop scheme (privileged access)."""
        return self._loop

    # ------------------------------------------------------------------ plant
    def _plant_reset(self, x: np.ndarray, v: np.ndarray, reference: Reference) -> None:
        cfg = self.config
        world = self._world
        if world is not None and self._stepped and not world.gui:
            world.close()  # a stepped headless world is replaced by a new one
        if world is None or world.closed:
            world = RobotWorld(
                cfg.num_members,
                physics_hz=cfg.loop.physics_hz,
                robot=self.robot,
                gui=self.render_mode == "human",
            )
            self._world = world
        elif self._stepped:
            world.restart()  # the GUI window stays: the engine returns to its initial state
        try:
            # fresh swarm simulation, allocator and tracker every episode: nothing carries over
            loop = build_two_loop(cfg, world=world, rng=self._fault_rng)
            loop.sim.model = self._model
            loop.sim.controller = self._controller
            loop.sim.reference = reference
            loop.reset(x, v)
        except BaseException:
            world.close()
            self._world = self._loop = None
            raise
        self._loop = loop
        self._stepped = False
        self._tails = []
        self._wall = None

    def _plant_step(self) -> PlantStep:
        loop = self._loop
        assert loop is not None
        self._stepped = True
        tick = loop.tick()
        rec = tick.step
        closest = tick.closest  # the robots' closest pair after every physics step
        extra = {
            "robot_tracking_error": float(tick.tracking_errors.max()),
            "robot_min_distance": closest,
            "robot_collision": closest < self.collision_distance,
            "wheel_saturated": bool(tick.wheel_saturated.any()),
            "window_start": bool(tick.window_start),
            "safety_rows": int(rec.safety_rows),
        }
        return PlantStep(
            rec.u, rec.control.nu, rec.allocation, rec.bound, rec.evaluation.effectiveness, extra
        )

    def _closest(self, plant: PlantStep | None) -> float:
        """The robots' closest pair over the tick (every tracker step): a robot
        collision ends the episode, whatever the swarm model's members do."""
        return self._min_dist if plant is None else float(plant.extra["robot_min_distance"])

    def _failed_extra(self) -> dict[str, Any]:
        return {
            "robot_tracking_error": 0.0,
            "robot_min_distance": float("inf"),
            "robot_collision": False,
            "wheel_saturated": False,
            "window_start": False,
            "safety_rows": 0,
        }

    def _plant_state(self) -> tuple[np.ndarray, np.ndarray, float]:
        loop = self._loop
        assert loop is not None
        x, v = loop.next_state()
        return x.copy(), v.copy(), loop.sim.t

    def _plant_close(self) -> None:
        if self._world is not None:
            self._world.close()
        self._world = self._loop = None

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode; see the class docstring."""
        faults = self.config.faults
        if faults.active and (seed is not None or self._fault_rng is None):
            # the faults' own stream: seeded with the episode (or the fault seed), so the
            # start placement (self.np_random) is the same with faults on or off
            self._fault_rng = fault_rng(seed, faults.seed)
        out = super().reset(seed=seed, options=options)
        if self.render_mode == "human":
            self._render_human()
        return out

    def step(self, action: Any):
        """Advance one control tick (1/60 s); see the class docstring."""
        out = super().step(action)
        if self.render_mode == "human" and self._loop is not None:
            self._render_human()
        return out

    # ------------------------------------------------------------------ render
    def _render_human(self, pace: bool = True) -> None:
        """Point the GUI camera at the swarm and keep real time (``render_mode="human"``)."""
        loop = self._loop
        assert loop is not None
        center = loop.robot_state.position.mean(axis=0)
        if self.camera == "overview":
            loop.world.follow_camera((0.0, 0.0), distance=22.0, yaw=90.0, pitch=-89.0)
        else:
            loop.world.follow_camera(center, distance=12.0, yaw=90.0, pitch=-35.0)
        if not pace:
            return
        now = time.perf_counter()
        if self._wall is not None:
            lag = self.dt - (now - self._wall)
            if lag > 0:
                time.sleep(lag)
        self._wall = time.perf_counter()

    def _render_frame(self) -> np.ndarray | None:
        from swarm_env.output.render import camera_preset, render_frame

        if self._loop is None:
            raise CallOrderError("the environment is closed")
        if self.render_mode == "human":
            self._render_human(pace=False)
            return None
        assert self._ev is not None and self._ref is not None
        out = self._ev.outputs
        robots = self._loop.robot_state.position
        center = robots.mean(axis=0)
        self._tails = (self._tails + [robots])[-90:]  # the robots' last 1.5 s of frames
        cam = camera_preset(
            self.camera,
            center=center,
            view_radius=self.task.view_radius,
            width=self.width,
            height=self.height,
        )
        paths: list = [(self.task.path, (150, 150, 150), 3)]
        if len(self._trail) >= 2:
            paths.append((np.array(self._trail)[:, :2], (0, 0, 0)))
        if len(self._tails) >= 2:
            tails = np.array(self._tails)
            colors = self._loop.world.robot_colors
            paths += [(tails[:, i], colors[i], 3) for i in range(len(colors))]
        return render_frame(
            self._loop.world,
            cam,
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
