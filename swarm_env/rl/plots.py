"""Figures of the RL baselines: errors against time over paired episodes, learning curves."""

from __future__ import annotations

from collections.abc import Collection, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from swarm_env.rl.records import EpisodeRecord

__all__ = ["plot_errors", "plot_learning_curves"]


def plot_errors(
    records: Mapping[str, list[EpisodeRecord]],
    path: str | Path,
    *,
    temperature_target: float,
    potential_target: float,
    title: str = "",
) -> Path:
    """Mean over episodes of the center, T and J errors against time, one line per policy.

    Episodes that terminated early drop out of the mean after their last step (so a
    line that goes on late may stand for a single surviving episode).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 8.5), sharex=True)
    panels = (
        ("|xbar - xbar_des| [m]", lambda r: r.center_error),
        ("|T - T_des|", lambda r: np.abs(r.temperature - temperature_target)),
        ("|J - J_des| [m²]", lambda r: np.abs(r.potential - potential_target)),
    )
    for label, recs in records.items():
        k = max(len(r.t) for r in recs)
        t = next(r.t for r in recs if len(r.t) == k)
        for ax, (_, series) in zip(axes, panels, strict=True):
            stack = np.full((len(recs), k), np.nan)
            for i, r in enumerate(recs):
                stack[i, : len(r.t)] = series(r)
            with np.errstate(all="ignore"):
                mean = np.nanmean(stack, axis=0)
            ax.plot(t, np.maximum(mean, 1e-6), label=label, lw=1.2)
    for ax, (ylabel, _) in zip(axes, panels, strict=True):
        ax.set_yscale("log")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    n = len(next(iter(records.values())))
    axes[0].set_title(title or f"errors, mean over {n} paired episodes")
    handles, labels = axes[0].get_legend_handles_labels()
    ncol = min(len(labels), 3)
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    rows = -(-len(labels) // ncol)
    fig.tight_layout(rect=(0, 0.03 * rows + 0.01, 1, 1))
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_learning_curves(
    curves: Mapping[str, Path | str],
    path: str | Path,
    *,
    expert: Mapping[str, float] | None = None,
    title: str = "",
    return_of: Collection[str] | None = None,
) -> Path:
    """Evaluation return and center RMSE against training steps, one line per run.

    Parameters
    ----------
    curves : mapping
        Label -> ``eval/curve.csv`` of a run (written by ``CurveCallback``).
    path : path
        The PNG to write.
    expert : mapping, optional
        The expert's ``return`` and ``center_rmse`` on the same evaluation episodes,
        drawn as dashed horizontal lines.
    return_of : collection of str, optional
        The labels whose return is drawn (default all; a run evaluated with other reward
        weights has returns on another scale).
    """
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for label, file in curves.items():
        with Path(file).open() as fh:
            rows = list(csv.DictReader(fh))
        steps = np.array([float(r["timesteps"]) for r in rows])
        for ax, key in zip(axes, ("return", "center_rmse"), strict=True):
            if key == "return" and return_of is not None and label not in return_of:
                ax.plot([], [], label=label)  # keeps the colours of the two panels alike
                continue
            ax.plot(steps, [float(r[key]) for r in rows], marker="o", ms=3, lw=1.2, label=label)
    if expert is not None:
        for ax, key in zip(axes, ("return", "center_rmse"), strict=True):
            ax.axhline(expert[key], color="k", ls="--", lw=1, label="expert")
    axes[0].set_yscale("symlog", linthresh=100.0)
    axes[0].set_ylabel("eval return (env reward)")
    axes[1].set_yscale("log")
    axes[1].set_ylabel("eval center RMSE [m]")
    axes[1].set_xlabel("training steps")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8, loc="lower right")
    axes[0].set_title(title or "learning curves")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
