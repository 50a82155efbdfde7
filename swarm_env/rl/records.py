"""The record of one episode, shared by rollouts, statistics and reports."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["EpisodeRecord"]


@dataclass
class EpisodeRecord:
    """One episode of one policy (arrays indexed by step, state before the step).

    Attributes
    ----------
    policy : str
    env_id : str
    action_mode : str
    episode : int
    seed : int
        The reset seed.
    obs0 : (obs_dim,) float32 array
        The first observation.
    t : (K,) array, s
    disturbance : (K, M, n) array, N
        The env's disturbance at ``t``.
    center_error, temperature, potential : (K,) arrays
    reward, u_effort, max_abs_u : (K,) arrays
    saturated, infeasible, collision : (K,) bool arrays
    terminated, truncated : bool
    termination : str or None
    metrics : dict
    """

    policy: str
    env_id: str
    action_mode: str
    episode: int
    seed: int
    obs0: np.ndarray
    t: np.ndarray
    disturbance: np.ndarray
    center_error: np.ndarray
    temperature: np.ndarray
    potential: np.ndarray
    reward: np.ndarray
    u_effort: np.ndarray
    max_abs_u: np.ndarray
    saturated: np.ndarray
    infeasible: np.ndarray
    collision: np.ndarray
    terminated: bool
    truncated: bool
    termination: str | None
    metrics: dict[str, Any] = field(default_factory=dict)
