"""Paired evaluation of policies on the same initial states (``energetic-swarm compare``).

Pairing
-------
Episode ``k`` of every policy starts from ``env.reset(seed=seed + k)``: the same
initial member state (the env draws it from its seeded generator), the same reference
and the same disturbance ``d(t)`` (the envs' disturbance is the deterministic
``2 sin t`` N along x; it is recorded per step anyway, with the time). Each policy
gets its own env instance per action mode; :func:`compare` checks that the first
observations and the recorded time and disturbance sequences agree across policies
and raises if they do not.

Metrics and their statistics are in :mod:`swarm_env.rl.statistics`, the episodes in
:mod:`swarm_env.rl.rollouts`, the files in :mod:`swarm_env.rl.reports`.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.errors import SimulationError
from swarm_env.rl.policies import PolicySpec, make_agent, parse_policies
from swarm_env.rl.reports import transfer_rows as build_transfer_rows
from swarm_env.rl.reports import write_outputs
from swarm_env.rl.rollouts import EpisodeRecord, Runner, run_episode
from swarm_env.rl.statistics import (
    METRICS,
    SuccessCriteria,
    confidence_interval,
    episode_metrics,
    summarize,
)
from swarm_env.validation import positive_int

__all__ = [
    "METRICS",
    "CompareResult",
    "EpisodeRecord",
    "SuccessCriteria",
    "compare",
    "confidence_interval",
    "episode_metrics",
    "run_episode",
    "summarize",
]


@dataclass
class CompareResult:
    """What :func:`compare` produced.

    Attributes
    ----------
    rows : list of dict
        One per policy (``comparison.csv``).
    records : dict
        policy label -> list of :class:`EpisodeRecord` (the evaluation env).
    transfer_rows : list of dict
        Models trained on another env: their rows on the training env and here.
    transfer_records : dict
        ``"<label> [<env id>]"`` -> records on the training env.
    files : dict
        name -> path of each file written.
    wall_time_s : float
    """

    rows: list[dict[str, Any]]
    records: dict[str, list[EpisodeRecord]]
    transfer_rows: list[dict[str, Any]]
    transfer_records: dict[str, list[EpisodeRecord]]
    files: dict[str, Path]
    wall_time_s: float


def _check_pairing(records: Mapping[str, list[EpisodeRecord]]) -> None:
    """Raise unless every policy's episode k started alike and saw the same t and d(t)."""
    labels = list(records)
    ref = records[labels[0]]
    for label in labels[1:]:
        for a, b in zip(ref, records[label], strict=True):
            k = min(len(a.t), len(b.t))
            if not (
                np.array_equal(a.obs0, b.obs0)
                and np.array_equal(a.t[:k], b.t[:k])
                and np.array_equal(a.disturbance[:k], b.disturbance[:k])
            ):
                raise SimulationError(
                    f"episode {a.episode} (seed {a.seed}) of {label!r} did not start from the "
                    f"same state or see the same disturbance as {labels[0]!r}"
                )


def compare(
    env_id: str,
    policies: str | list[str],
    out: str | Path,
    *,
    episodes: int = 10,
    seed: int = 0,
    steps: int | None = None,
    action_mode: str | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    transfer: bool = True,
    success: SuccessCriteria | None = None,
    progress: bool = False,
    plot: bool = True,
) -> CompareResult:
    """Run every policy on the same episodes of ``env_id`` and write the comparison.

    Parameters
    ----------
    env_id : str
    policies : str or list of str
        ``expert,zero,random,PATH.zip`` (see :mod:`swarm_env.rl.policies`).
    out : path
        Folder for ``comparison.md``, ``comparison.csv``, ``episodes.csv``,
        ``rollouts.npz``, ``errors.png`` (and ``transfer.csv``).
    episodes : int
        Episodes per policy; episode k resets with ``seed + k``.
    seed : int
    steps : int, optional
        Episode length (default the registered 1800 steps = 30 s).
    action_mode : {"virtual", "residual"}, optional
        Mode of ``zero``/``random``/``expert``; a model must have been trained with it.
    env_kwargs : mapping, optional
        ``gymnasium.make`` keywords of the evaluation env.
    transfer : bool
        Also run each model trained on another env id on its training env (same
        seeds and steps) and tabulate what it loses here (with the expert on both).
    success : SuccessCriteria, optional
        Default ``SuccessCriteria()``.
    progress : bool
        tqdm progress bar over episodes.
    plot : bool
        Write ``errors.png``.

    Returns
    -------
    CompareResult

    Raises
    ------
    ValueError, FileNotFoundError
        Bad arguments, unknown policies, a missing model file, or a model whose action
        mode or spaces do not fit the env (before any episode runs).
    """
    from tqdm.auto import tqdm

    from swarm_env.rl.config import check_env_id

    check_env_id(env_id)
    success = SuccessCriteria() if success is None else success
    episodes = positive_int("episodes", episodes, 1)
    seed = positive_int("seed", seed, 0)
    if steps is not None:
        steps = positive_int("steps", steps, 1)
    specs = parse_policies(policies, action_mode)
    runner = Runner(env_id, env_kwargs or {}, steps, success)
    seeds = [seed + k for k in range(episodes)]
    t0 = time.perf_counter()
    records: dict[str, list[EpisodeRecord]] = {}
    transfer_records: dict[str, list[EpisodeRecord]] = {}
    try:
        agents = {s.label: make_agent(s) for s in specs}
        for s in specs:  # spaces and action modes before any episode
            agents[s.label].start(runner.env(s.action_mode), seed)
        # the training env's keywords, but the env's default reward weights (a run may
        # have trained on others): returns on both envs are then comparable
        sources = {
            s.meta["env_id"]: {
                k: v for k, v in (s.meta.get("env_kwargs") or {}).items() if k != "reward_weights"
            }
            for s in specs
            if transfer and s.kind == "model" and s.meta["env_id"] != env_id
        }
        transferred = [s for s in specs if s.kind == "model" and s.meta["env_id"] in sources]
        total = episodes * (len(specs) + len(sources) + len(transferred))
        task = runner.env(specs[0].action_mode).unwrapped.task
        targets = (task.temperature_target, task.potential_target)
        with tqdm(total=total, desc="compare", disable=not progress) as bar:
            for s in specs:
                records[s.label] = runner.run(s, agents[s.label], seeds, bar)
            _check_pairing(records)
            for src_id, kwargs in sources.items():
                src = Runner(src_id, kwargs, steps, success)
                try:
                    expert = PolicySpec("expert", "expert", "residual")
                    transfer_records[f"expert [{src_id}]"] = src.run(
                        expert, make_agent(expert), seeds, bar
                    )
                    for s in specs:
                        if s.kind == "model" and s.meta["env_id"] == src_id:
                            transfer_records[f"{s.label} [{src_id}]"] = src.run(
                                s, agents[s.label], seeds, bar
                            )
                finally:
                    src.close()
    finally:
        runner.close()
    wall = time.perf_counter() - t0
    rows = [summarize(recs) for recs in records.values()]
    transfer_rows = build_transfer_rows(records, transfer_records)
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = write_outputs(
        out_dir,
        env_id,
        specs,
        rows,
        records,
        transfer_rows,
        transfer_records,
        {
            "episodes": episodes,
            "seed": seed,
            "steps": steps,
            "action_mode": action_mode,
            "env_kwargs": dict(env_kwargs or {}),
            "success": asdict(success),
            "wall_time_s": wall,
            "targets": {"temperature": targets[0], "potential": targets[1]},
        },
        plot,
    )
    return CompareResult(rows, records, transfer_rows, transfer_records, files, wall)
