"""``PointMassVectorEnv``: N point-mass swarms stepped as arrays (the id's vector entry point).

``gymnasium.make_vec("EnergeticSwarmPointMass-v0", num_envs=N,
vectorization_mode="vector_entry_point", **kwargs)`` returns it. Sub-env ``i`` after
``reset(seed=s)`` is the single env (``gymnasium.make(..., **kwargs)``) after
``reset(seed=s + i)``, step for step: the same initial-state draw from its own seeded
generator, the same model, sliding laws, allocation, RK4 step, reward, termination,
time limit and observation, evaluated for all N swarms at once. The sliding laws
(:func:`~swarm_env.core.sliding.sliding_law`), the RK4 step
(:func:`~swarm_env.core.simulation.rk4_step`), the observation
(:meth:`~swarm_env.envs.observation.ObservationLayout.observe`), the reward terms and the
episode-end tests (:mod:`~swarm_env.envs.reward`) and the action scaling
(:func:`~swarm_env.envs.spec.scale_action`) are the single env's own functions, called
on arrays with a leading axis N; the model and the task's time signals are batched in
:mod:`~swarm_env.envs.batched_model` and :mod:`~swarm_env.envs.batched_task`. The
allocation solves the pseudo-inverse for the whole batch and calls each sub-env's own
warm-started :class:`~swarm_env.allocation.QPAllocator` only where that answer breaks
the force bound (or B is rank deficient), as the single env's allocator does on its
fast path. Results agree with the single env to rounding (tests hold them to 1e-6
over whole episodes with autoresets).

Autoreset: ``AutoresetMode.NEXT_STEP`` (Gymnasium's default: the step after a sub-env
ended resets it, ignoring its action, with reward 0) or ``DISABLED`` (reset ended
sub-envs with ``reset(options={"reset_mask": mask})``). ``info`` holds arrays (N, ...)
with ``_key`` masks, as ``SyncVectorEnv`` merges them: the state entries (``t``,
``temperature``, ``potential``, ``center_error``, ``min_distance``, ``bound``) for every
sub-env, the step entries (``nu``, ``feasible``, ``allocation_residual``,
``max_abs_u``, ``u_effort``, ``saturated``, ``infeasible``, ``collision``, ``escaped``,
``termination``, ``reward_terms``) for the sub-envs that stepped. No rendering, and no
``compute_min_bound``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from swarm_env.allocation import DEFAULT_TOL, PINV_RCOND, QPAllocator, allocate
from swarm_env.core.simulation import rk4_step
from swarm_env.core.sliding import output_errors, sliding_law
from swarm_env.envs.batched_model import BatchedSwarmModel, batched_pinv
from swarm_env.envs.batched_task import BatchedReference, BatchedTask
from swarm_env.envs.expert import ExpertSpec
from swarm_env.envs.point_mass import EnergeticSwarmPointMassEnv
from swarm_env.envs.reward import (
    FORCE_TERMS,
    end_of_episode,
    force_summary,
    force_terms,
    squared_norm,
    state_terms,
    total_reward,
)
from swarm_env.envs.spec import MAX_EPISODE_STEPS, scale_action
from swarm_env.errors import CallOrderError, InvalidValueError
from swarm_env.validation import choice, positive_int

__all__ = ["PointMassVectorEnv"]

_MODES = {AutoresetMode.NEXT_STEP.value: AutoresetMode.NEXT_STEP,
          AutoresetMode.DISABLED.value: AutoresetMode.DISABLED}  # fmt: skip
_NON_FINITE, _COINCIDENT, _COLLISION, _ESCAPE = 1, 2, 3, 4
_REASONS = np.array([None, "non_finite", "coincident", "collision", "escape"], dtype=object)
_STATE_KEYS = ("t", "temperature", "potential", "center_error", "min_distance", "bound")


class PointMassVectorEnv(VectorEnv):
    """N copies of ``EnergeticSwarmPointMass-v0`` as one batched env (see the module doc).

    Parameters
    ----------
    num_envs : int
        N >= 1.
    max_episode_steps : int
        Truncation after this many steps (``make_vec`` passes the registered 1800).
    autoreset_mode : AutoresetMode or str
        ``NEXT_STEP`` (default) or ``DISABLED``.
    **kwargs
        The single env's keywords (``task``, ``num_members``, ``dim``, ``action_mode``,
        ``residual_scale``, ``reward_weights``, ``arena_radius``, ``collision_distance``);
        checked by it. ``render_mode`` must be None, ``compute_min_bound`` False and
        ``safety`` None (the barrier QP is not batched).

    Attributes
    ----------
    template : EnergeticSwarmPointMassEnv
        A single env with the same keywords (never stepped): task, scales, layout.
    expert_spec : ExpertSpec
    """

    def __init__(
        self,
        num_envs: int = 1,
        *,
        max_episode_steps: int = MAX_EPISODE_STEPS,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        **kwargs: Any,
    ) -> None:
        self.num_envs = positive_int("num_envs", num_envs)
        self.max_episode_steps = positive_int("max_episode_steps", max_episode_steps)
        mode = autoreset_mode.value if isinstance(autoreset_mode, AutoresetMode) else autoreset_mode
        self.autoreset_mode = _MODES[choice("autoreset_mode", mode, tuple(_MODES))]
        if kwargs.get("render_mode") is not None:
            raise InvalidValueError("PointMassVectorEnv does not render: use render_mode=None")
        if kwargs.get("compute_min_bound"):
            raise InvalidValueError("PointMassVectorEnv does not support compute_min_bound=True")
        if kwargs.get("safety") not in (None, False):
            raise InvalidValueError(
                "PointMassVectorEnv steps the paper's plain allocation only; for safety="
                f"{kwargs['safety']!r} use vectorization_mode='sync' or 'async'"
            )
        self.template = env = EnergeticSwarmPointMassEnv(**kwargs)
        self.task = task = env.task
        self.metadata = {"autoreset_mode": self.autoreset_mode, "render_modes": []}
        self.render_mode = None
        self.single_observation_space = env.observation_space
        self.single_action_space = env.action_space
        self.observation_space = batch_space(env.observation_space, self.num_envs)
        self.action_space = batch_space(env.action_space, self.num_envs)
        self.layout = env.layout
        self.action_mode = env.action_mode
        self.action_scale = env.action_scale
        self.residual_scale = env.residual_scale
        self.reward_weights = dict(env.reward_weights)
        self.num_members, self.dim, self.dt = env.num_members, env.dim, env.dt
        self.observation_names = env.observation_names
        self._model = BatchedSwarmModel(task.params)
        self._signals = BatchedTask(task)
        self.command_scale = env.command_scale
        self.arena_radius = env.arena_radius
        self.collision_distance = env.collision_distance
        n_env, m, n = self.num_envs, self.num_members, self.dim
        self._rngs: list[np.random.Generator | None] = [None] * n_env
        self._qp: list[QPAllocator | None] = [None] * n_env
        self._x = np.zeros((n_env, m, n))
        self._v = np.zeros((n_env, m, n))
        self._t = np.zeros(n_env)
        self._steps = np.zeros(n_env, dtype=np.int64)
        self._targets = np.zeros((n_env, 2))
        self._ev: Any = None
        self._ref: BatchedReference | None = None
        self._obs = np.zeros((n_env, self.layout.size), dtype=np.float32)
        self._ended = np.zeros(n_env, dtype=bool)  # ended last step (NEXT_STEP: reset now)
        self._started = False

    @property
    def expert_spec(self) -> ExpertSpec:
        """Observation layout, gains and action mode (as the single env's)."""
        return ExpertSpec(self.layout, self.task.gains, self.action_mode)

    # ------------------------------------------------------------------ reset
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-env (or those of ``options["reset_mask"]``); seed i = seed + i."""
        n_env = self.num_envs
        opts = dict(options or {})
        mask = opts.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n_env, dtype=bool)
        elif not (
            isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (n_env,)
        ):
            raise InvalidValueError(
                f"options['reset_mask'] must be a bool array of shape ({n_env},), got {mask!r}"
            )
        if seed is None:
            seeds: list[int | None] = [None] * n_env
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(n_env)]
        else:
            seeds = list(seed)
            if len(seeds) != n_env:
                raise InvalidValueError(f"seed must list {n_env} seeds, got {len(seeds)}")
        opts = self.template.check_reset_options(opts)
        self._reset_envs(np.flatnonzero(mask), seeds, opts)
        self._started = True
        info = self._state_info(mask)
        return self._obs.copy(), info

    def _reset_envs(self, idx: np.ndarray, seeds: list[int | None], opts: dict[str, Any]) -> None:
        task = self.task
        for i in idx:
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(seeds[i])
            if "x" in opts and "v" in opts:
                x0, v0 = opts["x"], opts["v"]
            else:
                x0, v0 = task.initial_state(self._rngs[i])
                x0 = opts.get("x", x0)
                v0 = opts.get("v", v0)
            self._x[i] = x0
            self._v[i] = v0
            # a fresh allocator per episode, as the single env's fresh simulation
            self._qp[i] = (
                QPAllocator(self.dim + 2, self.dim * self.num_members) if task.bounds else None
            )
        self._t[idx] = 0.0
        self._steps[idx] = 0
        self._targets[idx] = (
            opts.get("temperature_target", task.temperature_target),
            opts.get("potential_target", task.potential_target),
        )
        self._ended[idx] = False
        with np.errstate(all="ignore"):
            ev = self._model.evaluate(self._x, self._v)
        bad = idx[~self._finite(ev)[idx]]
        if bad.size:
            raise InvalidValueError(
                f"the initial state of sub-env(s) {bad.tolist()} gives a non-finite swarm "
                "model evaluation; use finite states of moderate size"
            )
        if self._ev is None:
            self._ev = ev
        else:
            self._merge(ev, idx)
        self._ref = self._signals.reference(self._t, self._targets)
        self._obs[idx] = self._observe()[idx]

    def _finite(self, ev: Any) -> np.ndarray:
        return self._finite_at(self._x, self._v, ev)

    @staticmethod
    def _finite_at(x: np.ndarray, v: np.ndarray, ev: Any) -> np.ndarray:
        """Swarms whose state and model evaluation are finite (and members distinct)."""
        state = x.sum(axis=(1, 2)) + v.sum(axis=(1, 2))
        model = ev.drift.sum(axis=1) + ev.effectiveness.sum(axis=(1, 2))
        return np.isfinite(state + model) & ~ev.coincident

    def _merge(self, ev: Any, idx: np.ndarray) -> None:
        """Copy sub-envs ``idx`` of ``ev`` into the current evaluation."""
        for name, value in vars(ev).items():
            getattr(self._ev, name)[idx] = value[idx]

    # ------------------------------------------------------------------ step
    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every sub-env that did not end last step; reset those that did (NEXT_STEP)."""
        if not self._started:
            raise CallOrderError("call reset() before step()")
        n_env, n = self.num_envs, self.dim
        a = np.array(actions, dtype=np.float64)  # a copy: scaled in place below
        if a.shape != (n_env, n + 2):
            raise InvalidValueError(f"actions must have shape ({n_env}, {n + 2}), got {a.shape}")
        resetting = self._ended.copy()
        if resetting.any() and self.autoreset_mode == AutoresetMode.DISABLED:
            raise CallOrderError(
                f"sub-env(s) {np.flatnonzero(resetting).tolist()} ended: reset them with "
                "reset(options={'reset_mask': mask}) (autoreset_mode=DISABLED)"
            )
        live = ~resetting
        if not np.isfinite(a[live]).all():
            bad = np.argwhere(~np.isfinite(a) & live[:, None])
            raise InvalidValueError(
                f"actions must be finite; got non-finite values at (sub-env, index) "
                f"{bad.tolist()} (allowed: finite values, clipped to [-1, 1])"
            )
        command = scale_action(a, self.command_scale)
        with np.errstate(all="ignore"):
            out = self._advance(command)
        obs, reward, terminated, info = out
        self._steps[live] += 1
        truncated = live & (self._steps >= self.max_episode_steps)
        if resetting.any():  # NEXT_STEP: these sub-envs start a new episode now
            self._reset_envs(np.flatnonzero(resetting), [None] * n_env, {})
            obs = self._obs
            reward[resetting] = 0.0
            terminated[resetting] = False
        self._ended = terminated | truncated
        info.update(self._state_info(np.ones(n_env, dtype=bool)))
        return obs.copy(), reward, terminated, truncated, info

    def _advance(self, command: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
        n_env, m, n = self.num_envs, self.num_members, self.dim
        ev, ref = self._ev, self._ref
        t = self._t
        live = ~self._ended
        if self.action_mode == "virtual":
            nu = command.copy()
        else:
            nu = sliding_law(self.task.gains, output_errors(ev, ref), ev.drift, ref)[0]
            nu += command
        bound = self._signals.bound(t)
        u, feasible, residual, status = self._allocate(ev.effectiveness, nu, bound, live)
        u3 = u.reshape(n_env, m, n)
        x_new, v_new, stage_coincident = self._rk4(u3)
        # the new state, kept only where it is finite (as the single env keeps its last)
        new_ev = self._model.evaluate(x_new, v_new)
        finite = self._finite_at(x_new, v_new, new_ev)
        failed = live & (stage_coincident | ~finite)
        keep = live & ~failed
        if keep.all():
            self._x, self._v, self._t, self._ev = x_new, v_new, t + self.dt, new_ev
        else:
            idx = np.flatnonzero(keep)
            self._x[idx], self._v[idx], self._t[idx] = x_new[idx], v_new[idx], t[idx] + self.dt
            self._merge(new_ev, idx)
        ev = self._ev
        self._ref = ref = self._signals.reference(self._t, self._targets)
        code = np.zeros(n_env, dtype=np.int8)
        code[live & ~finite] = _NON_FINITE
        code[live & (stage_coincident | new_ev.coincident)] = _COINCIDENT
        # reward terms and episode ends: the single env's functions, on the batch
        w = self.reward_weights
        e2 = squared_norm(ev.center - ref.center)
        t_des, j_des = self._targets[:, 0], self._targets[:, 1]
        terms = state_terms(w, e2, ev.temperature, ev.potential, t_des, j_des)
        if not keep.all():
            for val in terms.values():
                val[~keep] = 0.0
        collision, escape = end_of_episode(
            ev.min_distance, self.collision_distance, self._x, ref.center, self.arena_radius
        )
        collision &= keep
        escape &= keep
        code[collision] = _COLLISION
        code[escape] = _ESCAPE
        plant = live & ~stage_coincident  # a plant step was applied
        effort, max_u, saturated = force_summary(u3, bound)
        infeasible = ~feasible
        terms.update(force_terms(w, effort, saturated, infeasible))
        if not plant.all():
            for key in FORCE_TERMS:
                terms[key][~plant] = 0.0
        terminated = live & (code != 0)
        terms["termination"] = -w["termination"] * terminated
        reward = total_reward(terms, w)
        obs = self._observe()
        if keep.all():
            self._obs = obs
        else:
            self._obs[keep] = obs[keep]
        info = {
            "nu": nu if plant.all() else np.where(plant[:, None], nu, command),
            "allocation_status": np.where(plant, status, "none"),
            "feasible": feasible & plant,
            "allocation_residual": np.where(plant, residual, 0.0),
            "max_abs_u": np.where(plant, max_u, 0.0),
            "u_effort": np.where(plant, effort, 0.0),
            "saturated": saturated & plant,
            "infeasible": infeasible & plant,
            "collision": collision,
            "escaped": escape,
            "termination": _REASONS[code],
            "reward_terms": _with_masks(terms, live),
        }
        return self._obs, reward, terminated, _with_masks(info, live)

    def _rk4(self, u3: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One RK4 step with u held (:func:`~swarm_env.core.simulation.rk4_step`, as
        ``SwarmSimulation.advance``): x, v and a flag for the swarms whose members
        coincided at an intermediate stage."""
        model, signals, t = self._model, self._signals, self._t
        stage_r2: list[np.ndarray] = []

        def acceleration(xs: np.ndarray, vs: np.ndarray, tau: float) -> np.ndarray:
            u_in, r2_min = model.interaction(xs)
            stage_r2.append(r2_min)
            return model.acceleration(xs, vs, u3, signals.disturbance(t + tau), u_in)

        a0 = model.acceleration(self._x, self._v, u3, signals.disturbance(t), self._ev.interaction)
        x_new, v_new, _ = rk4_step(self._x, self._v, self.dt, a0, acceleration)
        stages = np.minimum(np.minimum(stage_r2[0], stage_r2[1]), stage_r2[2])
        return x_new, v_new, stages <= 0.0

    def _allocate(
        self, B: np.ndarray, nu: np.ndarray, bound: np.ndarray | None, live: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """u (N, k), feasible, residual and status per sub-env (see the module doc)."""
        u, residual, ok = batched_pinv(B, nu, PINV_RCOND)
        tol = DEFAULT_TOL * np.maximum(1.0, np.abs(nu).max(axis=1))
        feasible = ok & (residual <= tol)
        if bound is None:
            status = np.full(self.num_envs, "unconstrained", dtype=object)
            redo = np.flatnonzero(live & ~feasible)
            for i in redo:
                res = allocate(B[i], nu[i], method="pinv")
                u[i], residual[i], feasible[i], status[i] = (
                    res.u,
                    res.residual,
                    res.feasible,
                    res.status,
                )
            return u, feasible, residual, status
        status = np.full(self.num_envs, "optimal", dtype=object)
        over = np.abs(u).max(axis=1) > bound * (1.0 - 1e-9)
        # as QPAllocator.solve: its last active set is tried before the pinv fast path
        warm = np.array([qp is not None and qp.has_warm_start for qp in self._qp])
        for i in np.flatnonzero(live & (over | ~feasible | warm)):
            qp = self._qp[i]
            assert qp is not None
            res = qp.solve(B[i], nu[i], -bound[i], bound[i])
            u[i], residual[i], feasible[i], status[i] = (
                res.u,
                res.residual,
                res.feasible,
                res.status,
            )
        return u, feasible, residual, status

    # ------------------------------------------------------------------ observation
    def _observe(self) -> np.ndarray:
        ev = self._ev
        return self.layout.observe(
            ev,
            ev.drift,
            self._ref,
            self._targets,
            self._x,
            self._v,
            self._t,
            self.task.phase_rate,
            self._signals.bound(self._t),
        )

    def _state_info(self, mask: np.ndarray) -> dict[str, Any]:
        ev = self._ev
        bound = self._signals.bound(self._t)
        values = {
            "t": self._t.copy(),
            "temperature": ev.temperature.copy(),
            "potential": ev.potential.copy(),
            "center_error": np.sqrt(squared_norm(ev.center - self._ref.center)),
            "min_distance": ev.min_distance.copy(),
            "bound": np.full(self.num_envs, math.inf) if bound is None else bound.astype(float),
        }
        info: dict[str, Any] = {}
        for key in _STATE_KEYS:
            info[key] = values[key]
            info[f"_{key}"] = mask.copy()
        return info

    def close_extras(self, **kwargs: Any) -> None:
        """Nothing to release (no engine, no processes)."""
        self._qp = [None] * self.num_envs

    def __repr__(self) -> str:
        return (
            f"PointMassVectorEnv(num_envs={self.num_envs}, task={self.task.name!r}, "
            f"num_members={self.num_members}, dim={self.dim}, action_mode={self.action_mode!r})"
        )


def _with_masks(values: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """``values`` with a ``_key`` mask (a copy of ``mask``) after every key."""
    out: dict[str, Any] = {}
    for key, val in values.items():
        out[key] = val
        out[f"_{key}"] = mask.copy()
    return out
