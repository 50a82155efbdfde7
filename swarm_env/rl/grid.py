"""Training grids: every (algorithm, seed, action mode) through the resumable sweep runner.

Each job trains one run into ``OUT/runs/<algo>-<mode>-s<seed>/`` and returns a
summary of its ``train.json``; ``run_sweep`` saves the summary as
``OUT/results/<key>.json`` when the job finishes, records a failing job in
``OUT/failed/<key>.json`` without stopping the others, and skips finished keys when
the grid is run again. Jobs run in parallel local processes (default) or on Ray (a
local instance, or a cluster at ``address``); every worker sets
``torch.set_num_threads(1)`` so that K workers use K cores.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm_env.errors import InvalidValueError
from swarm_env.rl.config import check_algo, check_env_id, load_config

__all__ = ["GridResult", "grid_jobs", "run_grid", "train_job"]


def train_job(params: dict[str, Any]) -> dict[str, Any]:
    """One grid job (top-level, so it pickles for process pools and Ray)."""
    import torch

    torch.set_num_threads(1)  # one core per worker: 2 workers on 2 cores do not contend
    from swarm_env.rl.train import train

    result = train(
        params["algo"],
        params["env_id"],
        params["out"],
        steps=params["steps"],
        seed=params["seed"],
        action_mode=params["action_mode"],
        n_envs=params["n_envs"],
        config=params["config"],
        hyperparams=params["hyperparams"],
        progress=False,
        torch_threads=1,
    )
    s = result.summary
    return {
        "out": str(result.out_dir),
        "model": str(result.model_path),
        "best_model": str(result.best_model_path) if result.best_model_path else None,
        "num_timesteps": s["num_timesteps"],
        "wall_time_s": s["wall_time_s"],
        "best_mean_return": s["best_mean_return"],
        "best_timestep": s["best_timestep"],
        "last_mean_return": s["evaluations"]["mean_return"][-1]
        if s["evaluations"]["mean_return"]
        else None,
    }


@dataclass
class GridResult:
    """A grid's outcome: the sweep report and one row per job."""

    report: Any
    rows: list[dict[str, Any]]


def grid_jobs(
    algos: Sequence[str],
    seeds: Sequence[int],
    action_modes: Sequence[str],
    env_id: str,
    out: str | Path,
    *,
    steps: int | None = None,
    n_envs: int = 1,
    config: str | Path | None = None,
    hyperparams: Mapping[str, Any] | None = None,
) -> list[tuple[str, dict[str, Any]]]:
    """The ``(key, params)`` jobs of a grid; every configuration is checked here first.

    Raises
    ------
    ConfigError
        An unknown algorithm, env id or action mode, or a bad config for any job.
    ValueError
        Empty or duplicate grid axes, bad seeds or steps.
    """
    check_env_id(env_id)
    for name, axis in (("algos", algos), ("seeds", seeds), ("action_modes", action_modes)):
        if not axis:
            raise InvalidValueError(f"{name} must not be empty")
        if len(set(axis)) != len(axis):
            raise InvalidValueError(f"{name} has duplicates: {list(axis)}")
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise InvalidValueError(f"seeds must be integers >= 0, got {s!r}")
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
        raise InvalidValueError(f"steps must be an integer >= 1, got {steps!r}")
    runs = Path(out) / "runs"
    jobs = []
    for algo in algos:
        algo = check_algo(algo)
        for mode in action_modes:
            overrides = dict(hyperparams or {}, n_envs=n_envs)
            cfg = load_config(algo, env_id, mode, path=config, overrides=overrides)
            for seed in seeds:
                key = f"{algo}-{mode}-s{seed}"
                jobs.append(
                    (
                        key,
                        {
                            "algo": algo,
                            "env_id": env_id,
                            "action_mode": mode,
                            "seed": int(seed),
                            "steps": int(steps or cfg.run["n_timesteps"]),
                            "n_envs": int(n_envs),
                            "config": str(Path(config).resolve()) if config else None,
                            "hyperparams": dict(hyperparams or {}),
                            "out": str((runs / key).resolve()),
                        },
                    )
                )
    return jobs


def run_grid(
    algos: Sequence[str],
    seeds: Sequence[int],
    action_modes: Sequence[str],
    env_id: str,
    out: str | Path,
    *,
    steps: int | None = None,
    n_envs: int = 1,
    config: str | Path | None = None,
    hyperparams: Mapping[str, Any] | None = None,
    workers: int | None = None,
    ray: bool = False,
    address: str | None = None,
    progress: bool = True,
) -> GridResult:
    """Train the whole grid through :func:`swarm_env.studies.sweep.run_sweep` and tabulate it.

    Parameters
    ----------
    algos, seeds, action_modes : sequences
        The grid axes.
    env_id : str
    out : path
        Grid folder (``runs/``, ``results/``, ``failed/``, ``grid.md``).
    steps : int, optional
        Per run (default each section's ``n_timesteps``).
    n_envs : int
        Envs per run (default 1: the workers already fill the cores).
    config : path, optional
    hyperparams : mapping, optional
        As for :func:`swarm_env.rl.train.train`.
    workers : int, optional
        Local processes (default all cores) or local Ray CPUs.
    ray : bool
    address : str, optional
        Ray cluster address.
    progress : bool

    Returns
    -------
    GridResult
    """
    from swarm_env.studies.sweep import run_sweep

    jobs = grid_jobs(
        algos,
        seeds,
        action_modes,
        env_id,
        out,
        steps=steps,
        n_envs=n_envs,
        config=config,
        hyperparams=hyperparams,
    )
    report = run_sweep(
        jobs,
        train_job,
        out,
        workers=workers,
        ray=ray,
        address=address,
        progress=progress,
        desc="grid",
    )
    rows = []
    for key, params in jobs:
        res = report.results.get(key)
        status = (
            "failed"
            if key in report.failed
            else "skipped (done before)"
            if key in report.skipped
            else "done"
            if res is not None
            else "not run"
        )
        rows.append(
            {
                "run": key,
                "status": status,
                "steps": res["num_timesteps"] if res else params["steps"],
                "wall_time_s": res["wall_time_s"] if res else None,
                "best_mean_return": res["best_mean_return"] if res else None,
                "last_mean_return": res["last_mean_return"] if res else None,
                "error": report.errors.get(key, ""),
            }
        )
    lines = [
        f"# Training grid on `{env_id}`",
        "",
        "| run | status | steps | wall time [s] | best eval return | last eval return | error |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        cells = [
            r["run"],
            r["status"],
            str(r["steps"]),
            "-" if r["wall_time_s"] is None else f"{r['wall_time_s']:.1f}",
            "-" if r["best_mean_return"] is None else f"{r['best_mean_return']:.4g}",
            "-" if r["last_mean_return"] is None else f"{r['last_mean_return']:.4g}",
            r["error"].replace("|", "/")[:120],
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"Wall time of this call: {report.wall_time_s:.1f} s.", ""]
    (Path(out) / "grid.md").write_text("\n".join(lines))
    return GridResult(report, rows)
