"""Gymnasium environments of the energetic swarm.

=============================== ===============================================
``EnergeticSwarm-v0``           :class:`~swarm_env.envs.robot_env.EnergeticSwarmEnv`:
                                the ``wmr-circle`` task on six PyBullet robots
``EnergeticSwarmPointMass-v0``  :class:`~swarm_env.envs.point_mass.EnergeticSwarmPointMassEnv`:
                                the swarm model alone (circle or regulation task);
                                ``gymnasium.make_vec`` gives the batched
                                :class:`~swarm_env.envs.vector.PointMassVectorEnv`
=============================== ===============================================

Both are registered (string entry points, ``max_episode_steps`` =
:data:`~swarm_env.envs.spec.MAX_EPISODE_STEPS`, 1800 steps = 30 s at 60 Hz) when
``swarm_env`` is imported, so ``gymnasium.make("swarm_env:EnergeticSwarm-v0")`` works
without importing ``swarm_env`` first. Importing this package loads no physics engine;
the classes are imported lazily on attribute access.
"""

from __future__ import annotations

from typing import Any

import gymnasium

from swarm_env.envs.spec import MAX_EPISODE_STEPS

__all__ = [
    "MAX_EPISODE_STEPS",
    "ROBOT_ENV_ID",
    "POINT_MASS_ENV_ID",
    "EnergeticSwarmEnv",
    "EnergeticSwarmPointMassEnv",
    "PointMassVectorEnv",
    "register_envs",
]

ROBOT_ENV_ID = "EnergeticSwarm-v0"
POINT_MASS_ENV_ID = "EnergeticSwarmPointMass-v0"
#: Batched envs registered as the ids' ``vector_entry_point`` (``gymnasium.make_vec``).
_VECTOR_ENTRY_POINTS = {
    POINT_MASS_ENV_ID: "swarm_env.envs.vector:PointMassVectorEnv",
}
_ENTRY_POINTS = {
    ROBOT_ENV_ID: "swarm_env.envs.robot_env:EnergeticSwarmEnv",
    POINT_MASS_ENV_ID: "swarm_env.envs.point_mass:EnergeticSwarmPointMassEnv",
}


def register_envs() -> None:
    """Register both environments with Gymnasium (idempotent)."""
    for env_id, entry_point in _ENTRY_POINTS.items():
        if env_id not in gymnasium.registry:  # re-registering warns
            gymnasium.register(
                id=env_id,
                entry_point=entry_point,
                vector_entry_point=_VECTOR_ENTRY_POINTS.get(env_id),
                max_episode_steps=MAX_EPISODE_STEPS,
            )


def __getattr__(name: str) -> Any:
    # lazy: the robot env imports the physics engine, the point-mass env does not
    if name == "EnergeticSwarmEnv":
        from swarm_env.envs.robot_env import EnergeticSwarmEnv

        return EnergeticSwarmEnv
    if name == "PointMassVectorEnv":
        from swarm_env.envs.vector import PointMassVectorEnv

        return PointMassVectorEnv
    if name == "EnergeticSwarmPointMassEnv":
        from swarm_env.envs.point_mass import EnergeticSwarmPointMassEnv

        return EnergeticSwarmPointMassEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


register_envs()
