"""Constants, the task description and the plant's step report shared by the envs."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_env.allocation import AllocationResult
from swarm_env.core.params import ControllerGains, SwarmParams
from swarm_env.core.references import Reference
from swarm_env.core.simulation import BoundSchedule
from swarm_env.output.colors import TAB10

__all__ = [
    "ACTION_MODES",
    "BOUND_REF",
    "CONTROL_HZ",
    "DEFAULT_REWARD_WEIGHTS",
    "EPISODE_SECONDS",
    "MAX_EPISODE_STEPS",
    "PALETTE",
    "RENDER_MODES",
    "PlantStep",
    "TaskSpec",
    "scale_action",
]

#: Control rate of both environments, Hz: one env step = one control tick = 1/60 s.
CONTROL_HZ = 60
#: Episode length used for the time feature and the registered TimeLimit, s.
EPISODE_SECONDS = 30.0
#: ``max_episode_steps`` of the registered environments (30 s at 60 Hz).
MAX_EPISODE_STEPS = int(EPISODE_SECONDS * CONTROL_HZ)
ACTION_MODES = ("virtual", "residual")
RENDER_MODES = ("rgb_array",)
#: Default reward weights; see the environments' docstrings for the formula.
DEFAULT_REWARD_WEIGHTS: Mapping[str, float] = {
    "center": 1.0,  # per m^2 of center error
    "temperature": 1.0,  # per (T - T_des)^2
    "potential": 1.0,  # per ((J - J_des) / J_des)^2
    "effort": 1e-4,  # per N^2 of sum_k u_k^2
    "saturation": 0.1,  # per step with an active force bound
    "infeasible": 1.0,  # per step whose allocation missed B u = nu
    "termination": 100.0,  # once, on the terminating step
}
#: Reference force for the bound feature: ``BOUND_REF / U(t)`` (0 when unbounded), N.
BOUND_REF = 10.0
#: Member colours (matplotlib tab10, RGB 0-255), cycled.
PALETTE = TAB10


def scale_action(action: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """The command of normalised actions: clipped to [-1, 1] (documented), times ``scale``.

    Parameters
    ----------
    action : (..., n + 2) float64 array
        Finite actions (one env's or a batch); overwritten with the result.
    scale : (n + 2,) array
        nu per unit action (the env's ``command_scale``).

    Returns
    -------
    (..., n + 2) array
        ``action`` itself.
    """
    np.minimum(np.maximum(action, -1.0, out=action), 1.0, out=action)
    return np.multiply(scale, action, out=action)


@dataclass(frozen=True)
class TaskSpec:
    """Everything an environment needs to know about its task (internal).

    Attributes
    ----------
    name : str
    params : SwarmParams
    gains : ControllerGains
    make_reference : callable ``(T_des, J_des) -> Reference``
    initial_state : callable ``rng -> (x, v)``, (M, n) arrays
    disturbance : callable ``(t, M) -> (M, n)`` or None
    bounds : BoundSchedule or None
        None = unbounded pinv allocation.
    temperature_target, potential_target : float
        Default T_des, J_des.
    action_scale : (n + 2,) array
        nu per unit action (m/s^2, 1/s, J units / s^2).
    phase_rate : float, rad/s
        Angular rate of the phase features (the circle's).
    path : (K, 2) array or None
        Desired center path (first two axes), for rendering.
    view_radius : float, m
        Half-width of the rendered ground area around the origin.
    arena_radius : float, m
        A member farther than this from the desired center ends an episode (20 m for
        the paper's member counts, grown with the room per member).
    """

    name: str
    params: SwarmParams
    gains: ControllerGains
    make_reference: Callable[[float, float], Reference]
    initial_state: Callable[[np.random.Generator], tuple[np.ndarray, np.ndarray]]
    disturbance: Callable[[float, int], np.ndarray] | None
    bounds: BoundSchedule | None
    temperature_target: float
    potential_target: float
    action_scale: np.ndarray
    phase_rate: float
    path: np.ndarray | None
    view_radius: float
    arena_radius: float = 20.0


@dataclass
class PlantStep:
    """What one plant step reports back to :class:`SwarmEnvBase` (internal)."""

    u: np.ndarray  # (M, n) force held over the step, N
    nu: np.ndarray  # (n + 2,) virtual input asked of the allocation
    allocation: AllocationResult
    bound: float | None  # N, None = unbounded
    effectiveness: np.ndarray  # B at the step's start, for the optional LP
    extra: dict[str, Any]  # plant-specific info entries
