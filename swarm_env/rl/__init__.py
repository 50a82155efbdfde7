"""RL baselines for the swarm envs: stable-baselines3 training, paired comparison, grids.

=====================  =============================================================
:mod:`.config`         YAML configurations (``agents/*.yml``, package data ``swarm_env.agents``)
:mod:`.train`          :func:`train`: PPO / SAC with VecNormalize, eval, checkpoints
:mod:`.policies`       expert, zero, random and saved-model policies
:mod:`.evaluate`       :func:`compare`: paired episodes, metrics, tables, plots
:mod:`.sbs`            :func:`side_by_side_video`: expert and agent, same start
:mod:`.grid`           :func:`run_grid`: (algo, seed, mode) runs via ``run_sweep``
=====================  =============================================================

Importing this package imports neither stable-baselines3 nor torch (the ``rl``
extra); they are loaded by :func:`train` and when a saved model is evaluated. The
commands ``energetic-swarm train | compare | grid | sbs-video`` are in
:mod:`swarm_env.cli.rl`. See ``docs/rl.md``.
"""

from __future__ import annotations

from typing import Any

__all__ = ["compare", "run_grid", "side_by_side_video", "train"]


def __getattr__(name: str) -> Any:
    # lazy: keep `import swarm_env.rl` light (the CLI registers its commands with it)
    if name == "train":
        from swarm_env.rl.train import train

        return train
    if name == "compare":
        from swarm_env.rl.evaluate import compare

        return compare
    if name == "run_grid":
        from swarm_env.rl.grid import run_grid

        return run_grid
    if name == "side_by_side_video":
        from swarm_env.rl.sbs import side_by_side_video

        return side_by_side_video
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
