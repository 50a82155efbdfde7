"""Figures of the paper's runs (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_regulation", "plot_inputs", "plot_paths", "plot_outputs"]


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_regulation(series: dict[str, np.ndarray], metrics: dict[str, Any], path) -> Path:
    """Fig. 2: T and J against their targets, center error and max |u| over time."""
    t = series["t"]
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    ax = axes[0, 0]
    ax.plot(t, series["temperature"], label="T")
    ax.axhline(metrics["temperature_target"], color="k", ls="--", lw=1, label="T_des")
    ax.set_ylabel("temperature T")
    ax.legend()
    ax = axes[0, 1]
    ax.plot(t, series["potential"], color="C1", label="J")
    ax.axhline(metrics["potential_target"], color="k", ls="--", lw=1, label="J_des")
    ax.set_ylabel("potential J")
    ax.legend()
    ax = axes[1, 0]
    ax.semilogy(t, np.maximum(series["center_error"], 1e-12), color="C2")
    ax.set_ylabel("|xbar - xbar_des| (m)")
    ax.set_xlabel("t (s)")
    ax = axes[1, 1]
    ax.plot(t, series["max_abs_u"], color="C3")
    ax.set_ylabel("max_i |u_i| (N)")
    ax.set_xlabel("t (s)")
    for a in axes.flat:
        a.grid(alpha=0.3)
    m = series["u"].shape[1]
    fig.suptitle(f"Regulation of temperature and potential, {m} members (pinv allocation)")
    fig.tight_layout()
    return _save(fig, path)


def plot_outputs(series: dict[str, np.ndarray], path, *, title: str = "") -> Path:
    """T and J with their (possibly moving) references over time."""
    t = series["t"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharex=True)
    axes[0].plot(t, series["temperature"], label="T")
    axes[0].plot(t, series["temperature_ref"], "k--", lw=1, label="T_des")
    axes[0].set_ylabel("temperature T")
    axes[1].plot(t, series["potential"], color="C1", label="J")
    axes[1].plot(t, series["potential_ref"], "k--", lw=1, label="J_des")
    axes[1].set_ylabel("potential J")
    for a in axes:
        a.set_xlabel("t (s)")
        a.legend()
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


#: Up to this many members the legends name each one (ten colours tell them apart);
#: beyond, one entry stands for all of them.
LEGEND_MEMBERS = 10


def _label(noun: str, i: int, count: int) -> str | None:
    """Legend label of member ``i`` of ``count``: its own up to :data:`LEGEND_MEMBERS`,
    else one for the first and none for the others."""
    if count <= LEGEND_MEMBERS:
        return f"{noun} {i}"
    return f"{noun}s (all {count})" if i == 0 else None


def plot_inputs(series: dict[str, np.ndarray], path, *, title: str = "") -> Path:
    """Fig. 3: every member's force components over time with the bounds."""
    t = series["t"]
    u = series["u"]  # (K, M, n)
    m, n = u.shape[1], u.shape[2]
    fig, axes = plt.subplots(n, 1, figsize=(10, 2.6 * n), sharex=True, squeeze=False)
    colors = plt.get_cmap("tab10")
    for k in range(n):
        ax = axes[k, 0]
        for i in range(m):
            ax.plot(t, u[:, i, k], color=colors(i % 10), lw=0.9, label=_label("member", i, m))
        if "bound" in series and np.any(np.isfinite(series["bound"])):
            ax.plot(t, series["bound"], "k--", lw=1.2, label="bound")
            ax.plot(t, -series["bound"], "k--", lw=1.2)
        ax.set_ylabel(f"u_{'xyz'[k] if k < 3 else k} (N)")
        ax.grid(alpha=0.3)
    shown = min(m, LEGEND_MEMBERS) + 1
    axes[0, 0].legend(ncol=min(shown, 7), fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("t (s)")
    fig.suptitle(title or "High-level control input")
    fig.tight_layout()
    return _save(fig, path)


def plot_paths(
    robot_xy: np.ndarray,
    member_xy: np.ndarray,
    center_ref: np.ndarray,
    path,
    *,
    title: str = "",
) -> Path:
    """Fig. 4: robot paths against their swarm-model member paths and the desired center.

    Parameters
    ----------
    robot_xy, member_xy : (K, N, 2) arrays, m
    center_ref : (K, 2) array, m
    """
    fig, ax = plt.subplots(figsize=(7, 7))
    colors = plt.get_cmap("tab10")
    ax.plot(center_ref[:, 0], center_ref[:, 1], "k--", lw=1.5, label="desired center")
    for i in range(robot_xy.shape[1]):
        ax.plot(member_xy[:, i, 0], member_xy[:, i, 1], color=colors(i % 10), lw=2.5, alpha=0.35)
        ax.plot(
            robot_xy[:, i, 0], robot_xy[:, i, 1], color=colors(i % 10), lw=0.9,
            label=_label("robot", i, robot_xy.shape[1]),
        )  # fmt: skip
    ax.plot([], [], color="gray", lw=2.5, alpha=0.35, label="swarm-model member")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(title or "WMR trajectories with disturbance")
    fig.tight_layout()
    return _save(fig, path)
