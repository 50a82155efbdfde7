"""The scenario's sliding controller as an observation-based policy (SB3's ``predict``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_env.core.params import ControllerGains
from swarm_env.envs.observation import ObservationLayout, sliding_nu
from swarm_env.envs.spec import ACTION_MODES
from swarm_env.errors import InvalidTypeError, InvalidValueError

__all__ = ["ExpertPolicy", "ExpertSpec"]


@dataclass(frozen=True, eq=False)
class ExpertSpec:
    """What the expert needs to know about an env: its observation layout, gains and mode.

    Every swarm env (single or batched) has one as ``expert_spec``.
    """

    layout: ObservationLayout
    gains: ControllerGains
    action_mode: str

    def same_as(self, other: ExpertSpec) -> bool:
        """True if ``other`` describes the same observation, gains and action meaning."""
        a, b = self.layout, other.layout
        return (
            self.action_mode == other.action_mode
            and self.gains == other.gains
            and a.size == b.size
            and np.array_equal(a.gain, b.gain)
            and np.array_equal(a.action_scale, b.action_scale)
        )


def _unnormalised(env: Any) -> None:
    """Raise if a stable-baselines3 ``VecNormalize`` rescales the observations."""
    venv = env
    while venv is not None:
        if getattr(venv, "norm_obs", False) and hasattr(venv, "obs_rms"):
            raise InvalidTypeError(
                "ExpertPolicy reads raw observations; the env is wrapped in a VecNormalize "
                "with norm_obs=True: pass the VecEnv below it (VecNormalize.venv)"
            )
        venv = getattr(venv, "venv", None)


def _find_spec(env: Any) -> ExpertSpec:
    base = getattr(env, "unwrapped", env)
    spec = getattr(base, "expert_spec", None)
    if isinstance(spec, ExpertSpec):
        return spec
    getter = getattr(env, "get_attr", None)  # SB3 VecEnv, Gymnasium Sync/AsyncVectorEnv
    if callable(getter):
        try:
            specs = list(getter("expert_spec"))
        except AttributeError:
            specs = []
        if specs and all(isinstance(s, ExpertSpec) for s in specs):
            first = specs[0]
            if not all(first.same_as(s) for s in specs[1:]):
                raise InvalidTypeError(
                    "ExpertPolicy needs sub-environments with one observation layout, gains "
                    "and action mode; these differ between sub-environments"
                )
            return first
    raise InvalidTypeError(
        f"ExpertPolicy needs an EnergeticSwarm-v0 or EnergeticSwarmPointMass-v0 env (single, "
        f"a Gymnasium vector env or a stable-baselines3 VecEnv of them), got "
        f"{type(base).__name__}"
    )


class ExpertPolicy:
    """The sliding-mode controller of the swarm layer, acting on observations.

    The swarm envs' observation holds everything the sliding laws use (see
    :mod:`swarm_env.envs.observation`), so the expert is a function of the observation
    alone: it reads no env state and works on a single env, a Gymnasium vector env
    (``SyncVectorEnv``, ``AsyncVectorEnv``, the batched
    :class:`~swarm_env.envs.vector.PointMassVectorEnv`) or a stable-baselines3 ``VecEnv``
    (``DummyVecEnv``, ``SubprocVecEnv``; not below a ``VecNormalize`` that normalises
    observations), and ``predict`` takes one observation or a batch. SB3's
    ``evaluate_policy`` accepts it.

    The action returned is, in ``action_mode="virtual"``, ``clip(nu / action_scale, -1,
    1)`` as float32, nu being the laws at the observed state (equal to the env's own
    controller up to the observation's float32 rounding, about 1e-6 relative; clipped
    in the rare steps where the controller asks more than the scale: see the envs'
    action tables), and in ``action_mode="residual"`` zeros (the env adds the same
    controller itself, exactly).

    Parameters
    ----------
    env : env, vector env, VecEnv or ExpertSpec
        Anything with an ``expert_spec`` (found through Gymnasium wrappers) or a
        ``get_attr`` that reaches one in every sub-env; or the spec itself.

    Raises
    ------
    TypeError
        For an env that is not a swarm env, sub-envs that differ, or observations
        normalised by a ``VecNormalize``.
    """

    def __init__(self, env: Any) -> None:
        if isinstance(env, ExpertSpec):
            spec = env
            self.env = None
        else:
            _unnormalised(env)
            spec = _find_spec(env)
            self.env = env
        if spec.action_mode not in ACTION_MODES:
            raise InvalidTypeError(
                f"expert_spec.action_mode must be one of {list(ACTION_MODES)}, "
                f"got {spec.action_mode!r}"
            )
        self.spec = spec
        self.layout = spec.layout
        self.num_actions = spec.layout.dim + 2
        self.observation_shape = (spec.layout.size,)
        self.action_shape = (self.num_actions,)

    def nu(self, observation: Any) -> np.ndarray:
        """The controller's nu at the observed state(s), ``(..., n + 2)`` float64."""
        return sliding_nu(self._check(observation), self.layout, self.spec.gains)

    def _check(self, observation: Any) -> np.ndarray:
        obs = np.asarray(observation)
        if obs.ndim not in (1, 2) or obs.shape[-1] != self.layout.size:
            raise InvalidValueError(
                f"ExpertPolicy takes observations of shape ({self.layout.size},) or "
                f"(batch, {self.layout.size}), got shape {obs.shape}"
            )
        return obs

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """SB3-style ``predict``: ``(action, state)``.

        Parameters
        ----------
        observation : (obs_dim,) or (batch, obs_dim) array
        state, episode_start : ignored, returned / accepted for SB3 compatibility
        deterministic : bool
            Ignored: the expert is deterministic.

        Returns
        -------
        action : (n + 2,) or (batch, n + 2) float32 array
        state : the ``state`` given

        Raises
        ------
        ValueError
            For an observation of another shape.
        """
        obs = self._check(observation)
        if self.spec.action_mode == "residual":
            return np.zeros(obs.shape[:-1] + self.action_shape, dtype=np.float32), state
        nu = sliding_nu(obs, self.layout, self.spec.gains)
        action = np.clip(nu / self.layout.action_scale, -1.0, 1.0)
        return action.astype(np.float32), state
