"""A stable-baselines3 ``VecEnv`` over the batched point-mass env (imports SB3).

:class:`BatchedVecEnv` drives a :class:`~swarm_env.envs.vector.PointMassVectorEnv` with
autoreset disabled and resets ended sub-envs itself, the way SB3 expects: the
observation returned for an ended sub-env is the first of its next episode, the last
one is in ``info["terminal_observation"]``, and ``info["TimeLimit.truncated"]`` marks a
time-limit end (SB3 bootstraps those). The optional training shaping is
:class:`~swarm_env.rl.envs.TrainingWrapper`'s, applied to the whole batch.
Sub-env ``i`` is seeded with ``seed + i`` at the first reset after :meth:`seed`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from swarm_env.envs.vector import PointMassVectorEnv
from swarm_env.errors import InvalidValueError, UnknownOptionError, UnsupportedAttributeError

__all__ = ["BatchedVecEnv"]

_INFO_KEYS = ("center_error", "temperature", "potential", "saturated", "infeasible")


class BatchedVecEnv(VecEnv):
    """N point-mass swarms as one SB3 ``VecEnv``.

    Parameters
    ----------
    num_envs : int
    env_kwargs : mapping
        ``PointMassVectorEnv`` (single env) keywords, ``action_mode`` included.
    max_episode_steps : int, optional
        Default: the registered 1800.
    training_wrapper : mapping, optional
        :class:`~swarm_env.rl.envs.TrainingWrapper` keywords (training only).
    """

    def __init__(
        self,
        num_envs: int,
        env_kwargs: Mapping[str, Any],
        *,
        max_episode_steps: int | None = None,
        training_wrapper: Mapping[str, float] | None = None,
    ) -> None:
        kwargs = dict(env_kwargs)
        if max_episode_steps is not None:
            kwargs["max_episode_steps"] = int(max_episode_steps)
        self.venv = PointMassVectorEnv(num_envs, autoreset_mode=AutoresetMode.DISABLED, **kwargs)
        super().__init__(
            num_envs, self.venv.single_observation_space, self.venv.single_action_space
        )
        shaping = dict(training_wrapper or {})
        self.alive_bonus = float(shaping.pop("alive_bonus", 0.0))
        self.reward_scale = float(shaping.pop("reward_scale", 1.0))
        self.limit_penalty = float(shaping.pop("limit_penalty", 0.0))
        self.limits = (
            float(shaping.pop("max_center_error", math.inf)),
            float(shaping.pop("max_temperature_error", math.inf)),
            float(shaping.pop("max_potential_error", math.inf)),
        )
        if shaping:
            valid = [
                "alive_bonus",
                "limit_penalty",
                "max_center_error",
                "max_potential_error",
                "max_temperature_error",
                "reward_scale",
            ]
            raise UnknownOptionError(
                f"unknown training_wrapper key(s) {sorted(shaping)}; valid keys are {valid}"
            )
        task = self.venv.task
        self._targets = (task.temperature_target, task.potential_target)
        self._actions: np.ndarray | None = None

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> np.ndarray:
        seeds = list(self._seeds) if self._seeds else None
        obs, _ = self.venv.reset(seed=seeds, options=self._options_for_all())
        self._reset_seeds()
        self._reset_options()
        return obs

    def _options_for_all(self) -> dict[str, Any] | None:
        opts = self._options[0] if self._options else None
        if self._options and any(o != opts for o in self._options):
            raise InvalidValueError("BatchedVecEnv resets every sub-env with the same options")
        return dict(opts) if opts else None

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        assert self._actions is not None
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        reward = self.reward_scale * reward
        limited = np.zeros(self.num_envs, dtype=bool)
        if self.limit_penalty or any(math.isfinite(x) for x in self.limits):
            t_des, j_des = self._targets
            c_max, t_max, j_max = self.limits
            limited = ~terminated & (
                (info["center_error"] > c_max)
                | (np.abs(info["temperature"] - t_des) > t_max * t_des)
                | (np.abs(info["potential"] - j_des) > j_max * j_des)
            )
            terminated = terminated | limited
            reward = reward - self.limit_penalty * limited
        reward = reward + np.where(terminated, 0.0, self.alive_bonus)
        done = terminated | truncated
        infos: list[dict[str, Any]] = [
            {key: info[key][i] for key in _INFO_KEYS} for i in range(self.num_envs)
        ]
        if done.any():
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = obs[i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                if limited[i]:
                    infos[i]["training_limit"] = True
                if info["termination"][i] is not None:
                    infos[i]["termination"] = info["termination"][i]
            fresh, _ = self.venv.reset(options={"reset_mask": done})
            obs = obs.copy()
            obs[done] = fresh[done]
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        self.venv.close()

    def _indices(self, indices: None | int | Iterable[int]) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """The batched env's attribute (the same for every sub-env), once per index."""
        value = getattr(self.venv, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        raise UnsupportedAttributeError(
            f"BatchedVecEnv sub-envs share one batched env: attribute {attr_name!r} is fixed; "
            "set it on the batched env (BatchedVecEnv.venv) before training"
        )

    def env_method(
        self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any
    ) -> list[Any]:
        raise UnsupportedAttributeError(
            f"BatchedVecEnv has no per-sub-env method {method_name!r}: its sub-envs share one "
            "batched env; call methods on BatchedVecEnv.venv"
        )

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
