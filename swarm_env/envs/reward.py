"""The reward terms and episode-end tests of the swarm envs, as pure functions.

Each takes one swarm's values (scalars, (M, n) arrays) or a batch of them (a leading axis
N), so the single envs (:class:`~swarm_env.envs.base.SwarmEnvBase`) and the batched one
(:class:`~swarm_env.envs.vector.PointMassVectorEnv`) compute the reward with the same
code. The formula is in the envs' docstrings::

    r = - w_center |xbar - xbar_des|^2 - w_temperature (T - T_des)^2
        - w_potential ((J - J_des) / J_des)^2 - w_effort sum_k u_k^2
        - w_saturation [max|u| = U(t)] - w_infeasible [B u != nu]
        - w_termination [terminated]
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = [
    "FORCE_TERMS",
    "SATURATION_TOL",
    "STATE_TERMS",
    "end_of_episode",
    "force_summary",
    "force_terms",
    "squared_norm",
    "state_terms",
    "total_reward",
]

#: The terms of the state reached by a step (zero when the step failed).
STATE_TERMS = ("center", "temperature", "potential")
#: The terms of the force applied over a step (zero when no force was applied).
FORCE_TERMS = ("effort", "saturation", "infeasible")
#: ``max|u| >= U(t) (1 - SATURATION_TOL)`` counts as saturated.
SATURATION_TOL = 1e-9


def squared_norm(e: np.ndarray) -> Any:
    """``|e|^2`` over the last axis: a float for (n,), an (N,) array for (N, n)."""
    sq = np.vecdot(e, e)
    return float(sq) if e.ndim == 1 else sq


def state_terms(
    weights: Mapping[str, float],
    center_sq_error: Any,
    temperature: Any,
    potential: Any,
    temperature_target: Any,
    potential_target: Any,
) -> dict[str, Any]:
    """The :data:`STATE_TERMS` at the state a step reached.

    Parameters
    ----------
    weights : mapping
        The env's reward weights.
    center_sq_error : float or (N,) array
        ``|xbar - xbar_des|^2``, m^2.
    temperature, potential : float or (N,) array
        T and J.
    temperature_target, potential_target : float or (N,) array
        The episode's T_des and J_des.
    """
    return {
        "center": -weights["center"] * center_sq_error,
        "temperature": -weights["temperature"] * (temperature - temperature_target) ** 2,
        "potential": -weights["potential"]
        * ((potential - potential_target) / potential_target) ** 2,
    }


def force_summary(u: np.ndarray, bound: Any) -> tuple[Any, Any, Any]:
    """Effort, peak and saturation of the force held over a step.

    Parameters
    ----------
    u : (M, n) or (N, M, n) array
        Member forces, N.
    bound : float, (N,) array or None
        U(t), N; None when unbounded.

    Returns
    -------
    effort : float or (N,) array
        ``sum_k u_k^2``, N^2.
    max_abs_u : float or (N,) array
        ``max_k |u_k|``, N.
    saturated : bool or (N,) bool array
        ``max|u| >= U(t) (1 - SATURATION_TOL)`` (False when unbounded).
    """
    effort = np.einsum("...ij,...ij->...", u, u)
    max_u = np.abs(u).max(axis=(-2, -1))
    if bound is None:
        saturated = np.zeros(np.shape(max_u), dtype=bool)
    else:
        saturated = max_u >= bound * (1.0 - SATURATION_TOL)
    if u.ndim == 2:
        return float(effort), float(max_u), bool(saturated)
    return effort, max_u, saturated


def force_terms(
    weights: Mapping[str, float], effort: Any, saturated: Any, infeasible: Any
) -> dict[str, Any]:
    """The :data:`FORCE_TERMS` of a step's force (:func:`force_summary`) and allocation."""
    return {
        "effort": -weights["effort"] * effort,
        "saturation": -weights["saturation"] * (saturated * 1.0),
        "infeasible": -weights["infeasible"] * (infeasible * 1.0),
    }


def total_reward(terms: Mapping[str, Any], weights: Mapping[str, float]) -> Any:
    """The reward: the terms summed in the order of ``weights``."""
    return sum(terms[key] for key in weights)


def end_of_episode(
    closest: Any,
    collision_distance: float,
    x: np.ndarray,
    ref_center: np.ndarray,
    arena_radius: float,
) -> tuple[Any, Any]:
    """Whether the state a step reached ends the episode by a collision or an escape.

    Parameters
    ----------
    closest : float or (N,) array
        The closest pair, m (members, or the robot env's robots).
    collision_distance : float, m
        A pair closer than this collides (0 disables).
    x : (M, n) or (N, M, n) array
        Member positions, m.
    ref_center : (n,) or (N, n) array
        The desired center, m.
    arena_radius : float, m
        A member farther than this from the desired center escapes.

    Returns
    -------
    collision, escape : bool or (N,) bool arrays
        ``escape`` only where there is no collision (one cause per episode end).
    """
    collision = np.less(closest, collision_distance)
    far = x - ref_center[..., None, :]
    escape = ~collision & (np.einsum("...ij,...ij->...i", far, far).max(axis=-1) > arena_radius**2)
    if x.ndim == 2:
        return bool(collision), bool(escape)
    return collision, escape
