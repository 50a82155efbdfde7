"""The scenario's sliding controller as a policy with stable-baselines3's ``predict`` interface."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["ExpertPolicy"]


class ExpertPolicy:
    """The sliding-mode controller of the swarm layer, acting through an env's action space.

    The expert is *privileged*: it ignores the observation it is given and reads the
    base environment's internal state (``env.unwrapped``, found through any wrappers):
    the swarm model's evaluation at the current state and the reference at the current
    time, from which :meth:`SwarmEnvBase.expert_nu` computes the controller's nu. It is
    evaluated once per call, i.e. once per env step, at the state the next step starts
    from, the same rate at which an agent acts. Call :meth:`predict` with the env's
    latest observation (before stepping it), as in any rollout loop.

    The action returned is, in ``action_mode="virtual"``, ``clip(nu / action_scale, -1,
    1)`` as float32 (so nu is reproduced up to float32 rounding, except in the rare
    steps where the controller asks more than the scale: see the envs' action tables),
    and in ``action_mode="residual"`` zeros (the env adds the same controller itself,
    exactly).

    Parameters
    ----------
    env : gymnasium.Env
        A single (possibly wrapped) ``EnergeticSwarm-v0`` or ``EnergeticSwarmPointMass-v0``
        env. Vectorised envs are not supported (the expert needs one env's internals):
        build one ``ExpertPolicy`` per sub-env.

    Raises
    ------
    TypeError
        For a vectorised env or an env that is not a swarm env.
    """

    def __init__(self, env: Any) -> None:
        if hasattr(env, "num_envs"):
            raise TypeError(
                f"ExpertPolicy needs a single env, got a vectorised env with "
                f"num_envs={env.num_envs}; create one ExpertPolicy per sub-environment"
            )
        base = getattr(env, "unwrapped", env)
        if not callable(getattr(base, "expert_nu", None)):
            raise TypeError(
                f"ExpertPolicy needs an EnergeticSwarm-v0 or EnergeticSwarmPointMass-v0 env, "
                f"got {type(base).__name__}"
            )
        self.env = env
        self._base = base
        self.observation_space = env.observation_space
        self.action_space = env.action_space

    def action(self) -> np.ndarray:
        """The expert's action at the env's current state, (n + 2,) float32."""
        base = self._base
        if base.action_mode == "residual":
            return np.zeros(self.action_space.shape, dtype=np.float32)
        nu = base.expert_nu()
        return np.clip(nu / base.action_scale, -1.0, 1.0).astype(np.float32)

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """SB3-style ``predict``: ``(action, state)``; the observation only has its shape checked.

        Parameters
        ----------
        observation : (obs_dim,) array
            The env's latest observation (unused beyond the shape check: see the class doc).
        state, episode_start : ignored, returned / accepted for SB3 compatibility
        deterministic : bool
            Ignored: the expert is deterministic.

        Raises
        ------
        ValueError
            For a batched observation (leading dimension).
        """
        obs = np.asarray(observation)
        if obs.shape != self.observation_space.shape:
            raise ValueError(
                f"ExpertPolicy takes one observation of shape {self.observation_space.shape}, "
                f"got shape {obs.shape}; batched (VecEnv) observations are not supported"
            )
        return self.action(), state
