"""The part of the swarm environments that does not depend on the plant.

:class:`SwarmEnvBase` owns the normalised action and its conversion to the virtual input
``nu``, the observation, the reward and its terms, termination, ``info`` and the reset
options. A subclass provides the plant (the PyBullet two-loop scheme or the bare swarm
model) through five hooks (``_plant_reset``, ``_plant_step``, ``_plant_state``,
``_plant_close``, ``_render_frame``).

This module imports no physics engine.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from swarm_env.allocation import min_feasible_bound
from swarm_env.core.model import CoincidentMembersError, SwarmEvaluation
from swarm_env.core.references import Reference, ReferenceSample
from swarm_env.envs.adapters import ActionController, CachingReference, CachingSwarmModel
from swarm_env.envs.expert import ExpertSpec
from swarm_env.envs.observation import OBS_BOUND, ObservationLayout
from swarm_env.envs.reward import (
    end_of_episode,
    force_summary,
    force_terms,
    squared_norm,
    state_terms,
    total_reward,
)
from swarm_env.envs.spec import (
    ACTION_MODES,
    CONTROL_HZ,
    DEFAULT_REWARD_WEIGHTS,
    RENDER_MODES,
    PlantStep,
    TaskSpec,
    scale_action,
)
from swarm_env.errors import CallOrderError, InvalidValueError
from swarm_env.validation import check_options, choice, positive_float

__all__ = ["SwarmEnvBase"]


class SwarmEnvBase(gym.Env):
    """Common part of the swarm environments (see the subclasses for the spec).

    Parameters
    ----------
    task : TaskSpec
    render_mode : {"rgb_array"} or None
    action_mode : {"virtual", "residual"}
    residual_scale : float
        Residual per unit action as a fraction of :attr:`action_scale`.
    compute_min_bound : bool
        Solve the min-feasible-bound LP every step (about 3 ms) for ``info``.
    reward_weights : mapping, optional
        Overrides of :data:`DEFAULT_REWARD_WEIGHTS` (each >= 0).
    arena_radius : float, m
        A member farther than this from the desired center ends the episode.
    collision_distance : float, m
        Members (robots) closer than this end the episode (0 disables).

    Attributes
    ----------
    task : TaskSpec
    num_members, dim : int
        M and n.
    dt : float
        Step duration, 1/60 s.
    action_scale : (n + 2,) array
        nu per unit action in virtual mode (m/s^2, 1/s, m^2/s^2).
    residual_scale : (n + 2,) array
        nu per unit action added to the sliding controller's in residual mode.
    command_scale : (n + 2,) array
        The one of the two the action mode uses (:func:`~swarm_env.envs.spec.scale_action`).
    length_scale, speed_scale : float
        L (m) and V (m/s) of the relative member positions and velocities.
    observation_names : list of str
        One name per observation entry.
    reward_weights : dict of str to float
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": CONTROL_HZ}

    def __init__(
        self,
        task: TaskSpec,
        *,
        render_mode: str | None,
        action_mode: str,
        residual_scale: float,
        compute_min_bound: bool,
        reward_weights: Mapping[str, float] | None,
        arena_radius: float,
        collision_distance: float,
    ) -> None:
        super().__init__()
        if render_mode is not None:
            choice("render_mode", render_mode, (None, *RENDER_MODES))
        self.render_mode = render_mode
        self.action_mode = choice("action_mode", action_mode, ACTION_MODES)
        self.residual_fraction = positive_float("residual_scale", residual_scale)
        if not isinstance(compute_min_bound, (bool, np.bool_)):
            raise InvalidValueError(f"compute_min_bound must be a bool, got {compute_min_bound!r}")
        self.compute_min_bound = bool(compute_min_bound)
        self.reward_weights = self._weights(reward_weights)
        self.arena_radius = positive_float("arena_radius", arena_radius)
        self.collision_distance = positive_float(
            "collision_distance", collision_distance, allow_zero=True
        )
        self.task = task
        m, n = task.params.num_members, task.params.dim
        self.num_members, self.dim = m, n
        self.dt = 1.0 / CONTROL_HZ
        self.action_scale = np.asarray(task.action_scale, dtype=float).copy()
        self.residual_scale = self.residual_fraction * self.action_scale
        # Fixed observation scales (from the task's default targets, so they do not
        # change between episodes when a reset option changes the targets).
        self.layout = ObservationLayout.for_task(task)
        self.length_scale = self.layout.length_scale
        self.speed_scale = self.layout.speed_scale
        self.action_space = spaces.Box(-1.0, 1.0, shape=(n + 2,), dtype=np.float32)
        self.observation_names = self.layout.names()
        # finite bounds far outside operation (Gymnasium warns about infinite ones)
        self.observation_space = spaces.Box(
            -OBS_BOUND, OBS_BOUND, shape=(self.layout.size,), dtype=np.float32
        )
        self.command_scale = (
            self.action_scale if self.action_mode == "virtual" else self.residual_scale
        )
        self._controller = ActionController(task.gains, self.action_mode, n + 2)
        self._model = CachingSwarmModel(task.params)
        # episode state
        self._reference = CachingReference(
            task.make_reference(task.temperature_target, task.potential_target)
        )
        self._targets = (task.temperature_target, task.potential_target)
        self._ev: SwarmEvaluation | None = None
        self._ref: ReferenceSample | None = None
        self._x = np.zeros((m, n))
        self._v = np.zeros((m, n))
        self._t = 0.0
        self._e = np.zeros(n)  # center error at the current state, m
        self._e2 = 0.0  # its squared norm, m^2
        self._min_dist = math.inf
        self._obs: np.ndarray | None = None
        self._failed = False  # the plant failed (non-finite / coincident): reset needed
        self._trail: list[np.ndarray] = []

    # ------------------------------------------------------------------ plant hooks
    def _plant_reset(self, x: np.ndarray, v: np.ndarray, reference: Reference) -> None:
        raise NotImplementedError

    def _plant_step(self) -> PlantStep:
        raise NotImplementedError

    def _plant_state(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(x, v, t) the next control step evaluates at."""
        raise NotImplementedError

    def _plant_close(self) -> None:
        raise NotImplementedError

    def _render_frame(self) -> np.ndarray:
        raise NotImplementedError

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _weights(given: Mapping[str, float] | None) -> dict[str, float]:
        weights = dict(DEFAULT_REWARD_WEIGHTS)
        if given is None:
            return weights
        if not isinstance(given, Mapping):
            raise InvalidValueError(f"reward_weights must be a mapping, got {type(given).__name__}")
        unknown = sorted(set(given) - set(weights))
        if unknown:
            raise InvalidValueError(
                f"reward_weights has unknown key(s) {unknown}; valid keys are {sorted(weights)}"
            )
        for key, val in given.items():
            weights[key] = positive_float(f"reward_weights[{key!r}]", val, allow_zero=True)
        return weights

    def _bound_at(self, t: float) -> float | None:
        return None if self.task.bounds is None else self.task.bounds(t)

    def _closest(self, plant: PlantStep | None) -> float:
        """Closest pair (m) that ends an episode below ``collision_distance``: the
        members' (the robot env overrides it with its robots')."""
        return self._min_dist

    def _observe(self) -> np.ndarray:
        """Observation at the current state (layout: :mod:`swarm_env.envs.observation`)."""
        ev, ref = self._ev, self._ref
        assert ev is not None and ref is not None
        return self.layout.observe(
            ev.outputs,
            ev.drift,
            ref,
            self._targets,
            self._x,
            self._v,
            self._t,
            self.task.phase_rate,
            self._bound_at(self._t),
        )

    def _sync_state(self) -> bool:
        """Read the plant state, evaluate the model there and sample the reference.

        Returns False (and keeps the last state) if the state or its evaluation is not
        finite: the allocation would reject a non-finite B, and the model is undefined.
        """
        x, v, t = self._plant_state()
        if not math.isfinite(float(x.sum()) + float(v.sum())):
            return False
        ev = self._model.evaluate(x, v)  # may raise CoincidentMembersError: assign after
        if not math.isfinite(float(ev.drift.sum()) + float(ev.effectiveness.sum())):
            return False
        ref = self._reference.sample(t)
        self._x, self._v, self._t, self._ev, self._ref = x, v, t, ev, ref
        e = ev.outputs.center - ref.center
        self._e, self._e2 = e, squared_norm(e)
        self._min_dist = ev.min_distance  # pair distances come with the interaction
        return True

    def _state_info(self) -> dict[str, Any]:
        ev = self._ev
        assert ev is not None
        out = ev.outputs
        bound = self._bound_at(self._t)
        return {
            "t": self._t,
            "temperature": float(out.temperature),
            "potential": float(out.potential),
            "center_error": math.sqrt(self._e2),
            "min_distance": self._min_dist,
            "bound": math.inf if bound is None else float(bound),
        }

    @property
    def expert_spec(self) -> ExpertSpec:
        """Observation layout, controller gains and action mode, for :class:`ExpertPolicy`."""
        return ExpertSpec(self.layout, self.task.gains, self.action_mode)

    # ------------------------------------------------------------------ privileged API
    def expert_nu(self) -> np.ndarray:
        """The sliding controller's ``nu`` at the current state, from the env's own state.

        :class:`ExpertPolicy` computes the same from the observation (to float32 rounding).

        Returns
        -------
        (n + 2,) array
            (center accel m/s^2, T rate 1/s, J second derivative), what the scenario's
            own controller would ask at this control tick.
        """
        if self._ev is None or self._ref is None:
            raise CallOrderError("call reset() before expert_nu()")
        return self._controller.base.compute(self._ev, self._ref).nu

    # ------------------------------------------------------------------ gym API
    def check_reset_options(self, options: Mapping[str, Any] | None) -> dict[str, Any]:
        """``options`` of :meth:`reset` checked and converted (a new dict).

        Raises
        ------
        TypeError
            For an unknown key (the valid ones are listed).
        ValueError
            For a value of the wrong shape, or not finite / not positive.
        """
        opts = dict(options or {})
        check_options("reset", opts, ["x", "v", "temperature_target", "potential_target"])
        shape = (self.num_members, self.dim)
        for key in ("x", "v"):
            if key in opts:
                try:
                    arr = np.array(opts[key], dtype=float)
                except (TypeError, ValueError):
                    raise InvalidValueError(
                        f"options[{key!r}] must be a numeric {shape} array"
                    ) from None
                if arr.shape != shape:
                    raise InvalidValueError(
                        f"options[{key!r}] must have shape {shape} (num_members, dim), "
                        f"got {arr.shape}"
                    )
                if not np.all(np.isfinite(arr)):
                    raise InvalidValueError(f"options[{key!r}] must be finite, got {arr.tolist()}")
                opts[key] = arr
        for key in ("temperature_target", "potential_target"):
            if key in opts:
                opts[key] = positive_float(f"options[{key!r}]", opts[key])
        return opts

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; see the class docstring for the options."""
        super().reset(seed=seed)
        self._obs = None  # a failed reset leaves no episode to step
        opts = self.check_reset_options(options)
        if "x" in opts and "v" in opts:
            x0, v0 = opts["x"], opts["v"]
        else:
            x0, v0 = self.task.initial_state(self.np_random)
            x0 = opts.get("x", x0)
            v0 = opts.get("v", v0)
        t_des = opts.get("temperature_target", self.task.temperature_target)
        j_des = opts.get("potential_target", self.task.potential_target)
        self._targets = (t_des, j_des)
        self._reference = CachingReference(self.task.make_reference(t_des, j_des))
        self._controller.command[:] = 0.0
        self._plant_reset(x0, v0, self._reference)
        with np.errstate(over="ignore", invalid="ignore"):  # huge options: raise below
            ok = self._sync_state()
        if not ok:
            raise InvalidValueError(
                "the initial state (options 'x', 'v') gives a non-finite swarm model "
                "evaluation; use finite states of moderate size"
            )
        self._failed = False
        self._obs = self._observe()
        self._trail = [self._ev.outputs.center.copy()] if self.render_mode else []
        return self._obs.copy(), self._state_info()

    def _action_to_command(self, action: Any) -> np.ndarray:
        shape = self.action_space.shape
        if isinstance(action, np.ndarray) and action.shape == shape:
            a = action.astype(np.float64)  # fast path: the usual float32 (n + 2,) array
        else:
            try:
                a = np.array(action, dtype=np.float64)
            except (TypeError, ValueError):
                raise InvalidValueError(f"action must be a numeric array, got {action!r}") from None
            if a.shape != shape:
                if a.size != shape[0]:
                    raise InvalidValueError(f"action must have shape {shape}, got {a.shape}")
                a = a.reshape(shape)
        if not np.isfinite(a).all():
            bad = np.flatnonzero(~np.isfinite(a))
            raise InvalidValueError(
                f"action must be finite; got {a[bad].tolist()} at index {bad.tolist()} "
                f"(allowed: finite values, clipped to [-1, 1])"
            )
        return scale_action(a, self.command_scale)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Advance one control tick (1/60 s); see the class docstring."""
        if self._obs is None:
            raise CallOrderError("call reset() before step()")
        if self._failed:
            raise CallOrderError(
                "the episode ended on a non-finite or coincident state; call reset()"
            )
        self._controller.command[:] = self._action_to_command(action)
        w = self.reward_weights
        reason: str | None = None
        plant: PlantStep | None = None
        try:
            # overflow in a diverging state is detected below, not warned about
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                plant = self._plant_step()
                if not self._sync_state():
                    reason = "non_finite"
        except CoincidentMembersError:
            reason = "coincident"
        except FloatingPointError:
            reason = "non_finite"
        self._failed = reason is not None

        terms = dict.fromkeys(w, 0.0)
        info = self._state_info()  # after a failure: the last finite state
        if reason is None:
            ev = self._ev
            assert ev is not None and self._ref is not None
            out = ev.outputs
            terms.update(state_terms(w, self._e2, out.temperature, out.potential, *self._targets))
            collision, escape = end_of_episode(
                self._closest(plant),
                self.collision_distance,
                self._x,
                self._ref.center,
                self.arena_radius,
            )
            reason = "collision" if collision else "escape" if escape else None
            self._obs = self._observe()
        if plant is not None:
            effort, max_u, saturated = force_summary(plant.u, plant.bound)
            infeasible = not plant.allocation.feasible
            terms.update(force_terms(w, effort, saturated, infeasible))
            min_bound: float | None = None
            if self.compute_min_bound:
                min_bound = float(min_feasible_bound(plant.effectiveness, plant.nu))
            info["nu"] = plant.nu.copy()
            info["allocation_status"] = plant.allocation.status
            info["feasible"] = bool(plant.allocation.feasible)
            info["allocation_residual"] = float(plant.allocation.residual)
            info["min_feasible_bound"] = min_bound
            info["max_abs_u"] = max_u
            info["u_effort"] = effort
            info["saturated"] = bool(saturated)
            info["infeasible"] = bool(infeasible)
            info.update(plant.extra)
        else:  # failed inside the plant: nothing was applied
            info["nu"] = self._controller.command.copy()
            info["allocation_status"] = "none"
            info["feasible"] = False
            info["allocation_residual"] = 0.0
            info["min_feasible_bound"] = None
            info["max_abs_u"] = 0.0
            info["u_effort"] = 0.0
            info["saturated"] = False
            info["infeasible"] = False
            info.update(self._failed_extra())
        terminated = reason is not None
        if terminated:
            terms["termination"] = -w["termination"]
        reward = total_reward(terms, w)
        info["collision"] = reason == "collision"
        info["escaped"] = reason == "escape"
        info["termination"] = reason
        info["reward_terms"] = terms
        if self.render_mode and not self._failed:
            self._trail.append(self._ev.outputs.center.copy())
            del self._trail[: -4 * CONTROL_HZ]  # the last 4 s of the center's path
        assert self._obs is not None
        return self._obs.copy(), float(reward), terminated, False, info

    def _failed_extra(self) -> dict[str, Any]:
        """Plant-specific info entries when the plant step failed (same keys as ``extra``)."""
        return {}

    def render(self) -> np.ndarray | None:
        """RGB frame (H, W, 3) uint8 of the current state, or None without a render mode."""
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; pass render_mode='rgb_array'")
            return None
        if self._obs is None:
            raise CallOrderError("call reset() before render()")
        return self._render_frame()

    def close(self) -> None:
        """Release the plant's resources (safe to call more than once)."""
        self._plant_close()
