"""Building the environments of training and evaluation, and checking that two agree.

No stable-baselines3 or torch here: evaluation of the expert, ``zero`` and ``random``
needs only Gymnasium.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from swarm_env.envs import register_envs
from swarm_env.errors import InvalidValueError
from swarm_env.rl.config import check_env_id

__all__ = [
    "TrainingWrapper",
    "env_signature",
    "check_compatible",
    "make_env",
]


class TrainingWrapper(gym.Wrapper):
    """Training-only shaping: an alive bonus and early termination far from the targets.

    The swarm envs' reward is a sum of penalties, so ending an episode (a member leaving
    the arena) stops the penalties: without a bonus for staying alive a poor policy
    learns to escape fast, and episodes that have lost the circle spend most of their
    steps far from where the policy must learn. This wrapper gives ``reward_scale * r +
    alive_bonus`` on every step that does not terminate, and ends the episode with
    ``-limit_penalty`` when the center error, the relative T error or the relative J
    error exceeds its limit (without the penalty, leaving the region would be the
    cheapest way out of a costly episode).
    Evaluation (``compare``, the evaluation callback) uses the env's own reward and
    termination.

    Parameters
    ----------
    env : gymnasium.Env
    alive_bonus : float
        Added on every step that does not terminate.
    reward_scale : float
        Multiplies the env's reward first.
    limit_penalty : float
        Reward of the step that crosses a limit (added, as a cost).
    max_center_error : float, m
        Terminate when ``info["center_error"]`` exceeds it (inf: never).
    max_temperature_error, max_potential_error : float
        Terminate when ``|T - T_des| / T_des`` (``|J - J_des| / J_des``) exceeds it.
    """

    def __init__(
        self,
        env: gym.Env,
        alive_bonus: float = 0.0,
        reward_scale: float = 1.0,
        limit_penalty: float = 0.0,
        max_center_error: float = math.inf,
        max_temperature_error: float = math.inf,
        max_potential_error: float = math.inf,
    ) -> None:
        super().__init__(env)
        self.alive_bonus = float(alive_bonus)
        self.reward_scale = float(reward_scale)
        self.limit_penalty = float(limit_penalty)
        self.limits = (
            float(max_center_error),
            float(max_temperature_error),
            float(max_potential_error),
        )
        task = env.unwrapped.task
        self._targets = (task.temperature_target, task.potential_target)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the env, shape its reward and apply the training limits."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        penalty = 0.0
        if not terminated:
            t_des, j_des = self._targets
            c_max, t_max, j_max = self.limits
            if (
                info["center_error"] > c_max
                or abs(info["temperature"] - t_des) > t_max * t_des
                or abs(info["potential"] - j_des) > j_max * j_des
            ):
                terminated = True
                penalty = self.limit_penalty
                info = dict(info, training_limit=True)
        shaped = self.reward_scale * float(reward) + (0.0 if terminated else self.alive_bonus)
        shaped -= penalty
        return obs, shaped, terminated, truncated, info


def make_env(
    env_id: str,
    action_mode: str,
    *,
    env_kwargs: Mapping[str, Any] | None = None,
    max_episode_steps: int | None = None,
    render_mode: str | None = None,
    training_wrapper: Mapping[str, float] | None = None,
) -> gym.Env:
    """``gymnasium.make(env_id, action_mode=..., **env_kwargs)`` with an optional time limit.

    Parameters
    ----------
    env_id : str
        One of :data:`swarm_env.rl.config.ENV_IDS`.
    action_mode : {"virtual", "residual"}
    env_kwargs : mapping, optional
        Further ``gymnasium.make`` keywords (checked by the env itself).
    max_episode_steps : int, optional
        Replaces the registered 1800-step limit.
    render_mode : {"rgb_array"}, optional
    training_wrapper : mapping, optional
        :class:`TrainingWrapper` keywords (training only).
    """
    check_env_id(env_id)
    register_envs()
    kwargs = dict(env_kwargs or {})
    if max_episode_steps is not None:
        kwargs["max_episode_steps"] = int(max_episode_steps)
    env = gym.make(env_id, action_mode=action_mode, render_mode=render_mode, **kwargs)
    if training_wrapper:
        env = TrainingWrapper(env, **training_wrapper)
    return env


def env_signature(env: gym.Env) -> dict[str, Any]:
    """What a policy depends on in an env: spaces, observation names, action meaning.

    Returns
    -------
    dict
        JSON-able: ``observation_shape``, ``action_shape``, ``observation_names``,
        ``action_scale``, ``residual_scale``, ``action_mode``, ``task``,
        ``num_members``, ``dim``.
    """
    base = env.unwrapped
    return {
        "observation_shape": list(env.observation_space.shape),
        "action_shape": list(env.action_space.shape),
        "observation_names": list(getattr(base, "observation_names", [])),
        "action_scale": [float(v) for v in base.action_scale],
        "residual_scale": [float(v) for v in base.residual_scale],
        "action_mode": str(base.action_mode),
        "task": str(base.task.name),
        "num_members": int(base.num_members),
        "dim": int(base.dim),
    }


def check_compatible(trained: Mapping[str, Any], env: gym.Env, *, what: str = "the policy") -> None:
    """Raise unless ``env`` gives ``trained``'s policy the same observations and action meaning.

    Parameters
    ----------
    trained : mapping
        :func:`env_signature` of the env the policy was trained on (model metadata).
    env : gymnasium.Env
        The env it is about to act in.
    what : str
        Names the policy in the message.

    Raises
    ------
    ValueError
        Action modes differ, observation or action shapes differ, the observation
        layout (names) differs, or the action scales differ; the message lists both.
    """
    here = env_signature(env)
    env_id = env.spec.id if env.spec is not None else type(env.unwrapped).__name__
    if trained["action_mode"] != here["action_mode"]:
        raise InvalidValueError(
            f"{what} was trained with action_mode={trained['action_mode']!r} but {env_id} "
            f"has action_mode={here['action_mode']!r}; evaluate it with "
            f"action_mode={trained['action_mode']!r}"
        )
    for key, label in (
        ("observation_shape", "observation shape"),
        ("action_shape", "action shape"),
    ):
        if list(trained[key]) != list(here[key]):
            raise InvalidValueError(
                f"{what} expects {label} {tuple(trained[key])} but {env_id} has "
                f"{tuple(here[key])} (task {here['task']!r}, {here['num_members']} members, "
                f"dim {here['dim']}); only the default six-member planar circle task "
                f"transfers between EnergeticSwarmPointMass-v0 and EnergeticSwarm-v0"
            )
    names = trained.get("observation_names")
    if names and list(names) != here["observation_names"]:
        bad = next(
            i
            for i, (a, b) in enumerate(zip(names, here["observation_names"], strict=False))
            if a != b
        )
        raise InvalidValueError(
            f"{what} expects a different observation layout than {env_id}: entry {bad} is "
            f"{names[bad]!r} in training and {here['observation_names'][bad]!r} here"
        )
    key = "action_scale" if here["action_mode"] == "virtual" else "residual_scale"
    if not np.allclose(trained[key], here[key], rtol=1e-9, atol=0.0):
        raise InvalidValueError(
            f"{what} was trained with {key} {trained[key]} but {env_id} has {here[key]}: "
            f"the same action would mean a different virtual input"
        )
