"""``EnergeticSwarmPointMass-v0``: the swarm model alone (no physics engine in this module)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from swarm_env.core.references import Reference
from swarm_env.core.safety import SafetyConfig
from swarm_env.core.simulation import SwarmSimulation
from swarm_env.envs.base import SwarmEnvBase
from swarm_env.envs.spec import PALETTE, PlantStep
from swarm_env.envs.tasks import TASKS, circle_task, regulation_task
from swarm_env.scenarios.wmr_circle import safety_option
from swarm_env.validation import check_options, choice, positive_int

__all__ = ["EnergeticSwarmPointMassEnv"]

_MAKE_OPTIONS = (
    "task",
    "num_members",
    "dim",
    "render_mode",
    "action_mode",
    "residual_scale",
    "compute_min_bound",
    "reward_weights",
    "arena_radius",
    "collision_distance",
    "safety",
    "width",
    "height",
)


class EnergeticSwarmPointMassEnv(SwarmEnvBase):
    """Energetic swarm control on the point-mass swarm model (``EnergeticSwarmPointMass-v0``).

    ## Description

    The agent drives the *virtual input* nu = (nu_c, nu_T, nu_J) of an energetic swarm
    of M point masses in n dimensions: the center acceleration (n), the rate of
    the swarm temperature T and the second derivative of the swarm potential J. The
    allocation turns nu into member forces u (``B u = nu``), the swarm model
    integrates them (RK4, u held over the step, disturbance evaluated inside). This is
    the ``wmr-circle`` task of :mod:`swarm_env.scenarios.wmr_circle` without the robots
    (``task="circle"``: center on (5 cos t, 5 sin t) m in the first two axes,
    d_i = 2 sin t N along x, QP allocation bounded by 25 N before 5 s and 17 N after,
    T_des = 1, J_des = 30 for M = 6) or the paper's regulation run
    (``task="regulation"``: M = 20, center at the origin, T_des = 1, J_des = 200,
    unbounded pinv allocation, no disturbance). Other M keep J_des / M (and the initial
    spacing); see :mod:`swarm_env.envs.tasks`. These tasks were tuned at the paper's
    sizes only: at M = 100 the bounded circle allocation is infeasible from the start
    and the expert loses the swarm within a second. One step is one control tick,
    dt = 1/60 s (``metadata["render_fps"] = 60``).

    ## Action space

    ``Box(-1, 1, (n + 2,), float32)``; out-of-range entries are clipped to [-1, 1],
    non-finite ones raise ``ValueError``. With ``s = action_scale``:

    | index  | ``action_mode="virtual"``: nu = s * a          | s: circle | s: regulation |
    |--------|------------------------------------------------|-----------|---------------|
    | 0..n-1 | center acceleration nu_c, m/s^2                | 12        | 5             |
    | n      | temperature rate nu_T, 1/s                     | 10        | 16            |
    | n+1    | potential second derivative nu_J, m^2/s^2      | 120       | 1000          |

    The scales are the largest |nu| per channel the expert asked over ten 30 s
    episodes (seeds 0-9), rounded up (circle: (10.97, 9.14, 8.30, 106) on
    ``EnergeticSwarm-v0`` and (9.41, 8.13, 9.05, 70.0) here, one scale for all center
    axes; regulation: (4.50, 4.63, 16.0, 911) here at M = 20); see
    ``benchmarks.envs.expert_nu_percentiles`` and
    :data:`swarm_env.envs.tasks.CIRCLE_ACTION_SCALE` for why not the 99.5th
    percentile. The J scale is for the paper's J_des and scales with J_des for other M.

    ``action_mode="residual"``: nu = nu_sliding(state) +
    ``residual_scale`` * s * a, where nu_sliding is the scenario's sliding controller
    at the current state (zero action = the scenario's own closed loop, exactly);
    ``residual_scale`` defaults to 0.25.

    ## Observation space

    ``Box(-10, 10, (3n + 9 + 2Mn,), float32)``; every entry is scaled as listed,
    non-finite values are replaced (NaN -> 0, +-inf -> +-10) and the result is clipped
    to [-10, 10]. Names: :attr:`observation_names`.

    | index           | quantity                                      | unit  | divided by |
    |-----------------|-----------------------------------------------|-------|------------|
    | 0..n-1          | center error xbar - xbar_des                  | m     | 1 m        |
    | n..2n-1         | its rate vbar - xbar_des'                     | m/s   | 1 m/s      |
    | 2n              | T - T_des                                     | -     | T_des*     |
    | 2n+1            | J - J_des                                     | m^2   | J_des*     |
    | 2n+2            | J' - J_des'                                   | m^2/s | J_des*     |
    | 2n+3..3n+2      | xbar_des'' (reference center acceleration)    | m/s^2 | s_c        |
    | 3n+3            | T_des'                                        | 1/s   | s_T        |
    | 3n+4            | J_des''                                       | m^2/s^2 | s_J      |
    | 3n+5, 3n+6      | cos, sin of the circle phase w t (w = 1 rad/s)| -     | -          |
    | 3n+7            | t / 30 s (time in episode)                    | -     | -          |
    | 3n+8            | bound in force: 10 N / U(t) (0 = unbounded)   | -     | -          |
    | 3n+9 ..         | x_i - xbar, member-major (M n)                | m     | L          |
    | 3n+9+Mn ..      | v_i - vbar, member-major (M n)                | m/s   | V          |

    ``s_c, s_T, s_J`` are the action scales above; ``T_des*``, ``J_des*`` the task's
    default targets (fixed at construction, also when a reset option changes this
    episode's targets); ``L = sqrt(2 J_des* / sum alpha)`` (the members' rms distance
    from the center at the target; 3.16 m for the circle, 4.47 m for regulation) and
    ``V = sqrt(2 M T_des* / sum wtilde)`` (rms speed relative to the bulk at the target,
    1.41 m/s). Units of J assume unit weights alpha. The reference
    derivatives of the constant T_des, J_des are zero; they are observed so that the
    layout does not change with the reference.

    ## Rewards

    At the state reached by the step, with the force u (M n values, N) held over it::

        r = - w_center |xbar - xbar_des|^2 - w_temperature (T - T_des)^2
            - w_potential ((J - J_des) / J_des)^2 - w_effort sum_k u_k^2
            - w_saturation [max|u| = U(t)] - w_infeasible [B u != nu]
            - w_termination [terminated]

    Defaults (``reward_weights`` overrides any of them): center 1 (1/m^2), temperature
    1, potential 1, effort 1e-4 (1/N^2), saturation 0.1, infeasible 1, termination
    100. Each term is in ``info["reward_terms"]``; they sum to the reward exactly.

    ## Starting state

    ``reset(seed=s)`` draws the scenario's initial state from ``self.np_random``:
    circle: positions uniform in a 3 m ball around (5, 0) at least 1 m apart,
    velocities (0, 5) + N(0, 1) m/s (for M = 6, n = 2 exactly
    ``WmrConfig(seed=s).initial_state(np.random.default_rng(s))``); regulation:
    a 3 m ball around the origin, 0.5 m apart, N(0, 1) m/s (``run_regulation``'s
    draw). Other M and n widen the ball to keep the density. Options
    (``reset(options=...)``, this episode only; unknown keys raise ``TypeError``
    listing the valid ones): ``x``, ``v`` ((M, n) arrays: initial positions, m, and
    velocities, m/s), ``temperature_target``, ``potential_target`` (T_des, J_des > 0).

    ## Episode end

    Terminated when two members come closer than ``collision_distance`` (default
    0.4 m, a little inside the robots' 0.5 m, twice their body radius; 0 disables), a
    member is farther than ``arena_radius`` (default: the task's, 20 m at the paper's
    member counts) from the desired center, the state becomes non-finite, or two members
    coincide (``CoincidentMembersError`` is caught; the last finite observation is
    returned). ``info["termination"]`` names the cause.
    Truncated by the registered ``TimeLimit`` after 1800 steps (30 s).

    ## Info

    Every step: ``t`` (s), ``temperature``, ``potential``, ``center_error`` (m, norm),
    ``min_distance`` (m), ``bound`` (N, inf if unbounded), ``nu`` (applied virtual
    input), ``allocation_status``, ``feasible``, ``allocation_residual``,
    ``min_feasible_bound`` (N; the LP costs about 3 ms, so it is only solved with
    ``compute_min_bound=True`` and is ``None`` otherwise: NaN would make the info
    compare unequal to itself in Gymnasium's determinism checks), ``max_abs_u`` (N),
    ``u_effort`` (sum u^2, N^2), ``saturated``, ``infeasible``, ``collision``,
    ``escaped``, ``termination`` (None or "collision", "escape", "non_finite",
    "coincident"), ``reward_terms``.

    ## Arguments

    ``gymnasium.make("EnergeticSwarmPointMass-v0", task="circle", num_members=None,
    dim=2, render_mode=None, action_mode="virtual", residual_scale=0.25,
    compute_min_bound=False, reward_weights=None, arena_radius=None,
    collision_distance=0.4, safety=None, width=320, height=320)``. ``num_members``
    defaults to the task's (6 / 20); the circle needs ``dim >= 2``. ``safety=True`` adds
    the robots' pairwise collision barriers and acceleration limits
    (:data:`~swarm_env.scenarios.wmr_circle.DEFAULT_SAFETY`) to the allocation, or pass a
    :class:`~swarm_env.core.safety.SafetyConfig`; None / False keep the paper's plain
    allocation (the default, on which the shipped models were trained); ``info`` then
    carries ``safety_rows``. ``render_mode="rgb_array"`` draws
    the members (coloured dots), the desired path (grey), the desired center (white
    ring) and the swarm center with its recent path (black), first two axes, ``width``
    x ``height`` pixels (PIL). Unknown keywords raise ``TypeError`` listing the valid
    ones; invalid values raise ``ValueError`` naming the argument.

    ## Version history

    * v0: initial version.
    """

    def __init__(
        self,
        *,
        task: str = "circle",
        num_members: int | None = None,
        dim: int = 2,
        render_mode: str | None = None,
        action_mode: str = "virtual",
        residual_scale: float = 0.25,
        compute_min_bound: bool = False,
        reward_weights: Mapping[str, float] | None = None,
        arena_radius: float | None = None,
        collision_distance: float = 0.4,
        safety: bool | SafetyConfig | None = None,
        width: int = 320,
        height: int = 320,
        **unknown: Any,
    ) -> None:
        check_options("make", unknown, _MAKE_OPTIONS)
        choice("task", task, TASKS)
        if num_members is not None:
            num_members = positive_int("num_members", num_members, 2)
        build = circle_task if task == "circle" else regulation_task
        spec = build(num_members=num_members, dim=dim)
        super().__init__(
            spec,
            render_mode=render_mode,
            action_mode=action_mode,
            residual_scale=residual_scale,
            compute_min_bound=compute_min_bound,
            reward_weights=reward_weights,
            arena_radius=spec.arena_radius if arena_radius is None else arena_radius,
            collision_distance=collision_distance,
        )
        self.safety = None if safety is None else safety_option(safety)
        self.width = positive_int("width", width, 16)
        self.height = positive_int("height", height, 16)
        self._sim: SwarmSimulation | None = None

    # ------------------------------------------------------------------ plant
    def _plant_reset(self, x: np.ndarray, v: np.ndarray, reference: Reference) -> None:
        task = self.task
        # a fresh simulation per episode: the QP allocator's warm start must not carry over
        self._sim = SwarmSimulation(
            self._model,
            reference,
            controller=self._controller,
            disturbance=task.disturbance,
            dt=self.dt,
            allocation="pinv" if task.bounds is None else "qp",
            bounds=task.bounds,
            safety=self.safety,
        )
        self._sim.reset(x, v)

    def _plant_step(self) -> PlantStep:
        assert self._sim is not None
        rec = self._sim.step()
        return PlantStep(
            rec.u,
            rec.control.nu,
            rec.allocation,
            rec.bound,
            rec.evaluation.effectiveness,
            {"safety_rows": int(rec.safety_rows)},
        )

    def _plant_state(self) -> tuple[np.ndarray, np.ndarray, float]:
        assert self._sim is not None
        return self._sim.x, self._sim.v, self._sim.t

    def _plant_close(self) -> None:
        self._sim = None

    # ------------------------------------------------------------------ render
    def _render_frame(self) -> np.ndarray:
        w, h = self.width, self.height
        img = Image.new("RGB", (w, h), (250, 250, 250))
        draw = ImageDraw.Draw(img)
        px_per_m = min(w, h) / (2.0 * self.task.view_radius)

        def to_px(points: np.ndarray) -> list[tuple[float, float]]:
            pts = np.zeros((len(points), 2))
            k = min(2, points.shape[1])
            pts[:, :k] = points[:, :k]
            return [(w / 2 + px_per_m * a, h / 2 - px_per_m * b) for a, b in pts.tolist()]

        def dot(point: np.ndarray, radius: float, fill: tuple[int, int, int], **kw: Any) -> None:
            ((cx, cy),) = to_px(point.reshape(1, -1))
            draw.ellipse((cx - radius, cy - radius, cx + radius, cy + radius), fill=fill, **kw)

        if self.task.path is not None:
            draw.line(to_px(self.task.path), fill=(160, 160, 160), width=2)
        if len(self._trail) >= 2:
            draw.line(to_px(np.array(self._trail)), fill=(0, 0, 0), width=1)
        assert self._ref is not None and self._ev is not None
        dot(self._ref.center, 5, (255, 255, 255), outline=(0, 0, 0), width=2)
        for i, x in enumerate(self._x):
            dot(x, 4, PALETTE[i % len(PALETTE)])
        dot(self._ev.outputs.center, 3, (0, 0, 0))
        out = self._ev.outputs
        text = f"t = {self._t:5.2f} s\nT = {out.temperature:6.3f}\nJ = {out.potential:7.2f}"
        draw.multiline_text((4, 4), text, fill=(0, 0, 0))
        return np.asarray(img, dtype=np.uint8).copy()

    def __repr__(self) -> str:
        return (
            f"EnergeticSwarmPointMassEnv(task={self.task.name!r}, num_members={self.num_members}, "
            f"dim={self.dim}, action_mode={self.action_mode!r})"
        )
