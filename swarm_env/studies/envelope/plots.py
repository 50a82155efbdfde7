"""Figures of the envelope study: Fig. 1 as a contour map and a 3-D surface, residuals."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.studies.envelope.fit import predict

__all__ = ["plot_envelope", "plot_residuals", "plot_surface", "plot_tracking"]


def _pyplot():
    import matplotlib.pyplot as plt

    from swarm_env.output import plots  # noqa: F401  (selects the Agg backend)

    return plt


def _grid(summary: dict[str, Any], key: str = "experimental"):
    """(ts, js, values (J, T) with NaN where a point is missing or not reached)."""
    pts = summary["points"]
    ts = sorted({p["T"] for p in pts})
    js = sorted({p["J"] for p in pts})
    grid = np.full((len(js), len(ts)), np.nan)
    for p in pts:
        if p["reached"]:
            grid[js.index(p["J"]), ts.index(p["T"])] = p[key]
    return ts, js, grid


def _label(summary: dict[str, Any]) -> str:
    n = len(summary.get("initial_conditions", []))
    return f"{summary['statistic']} of {n} initial conditions"


def _contour(ax, fig, summary: dict[str, Any]) -> None:
    pts = summary["points"]
    ts, js, grid = _grid(summary)
    tt, jj = np.meshgrid(ts, js)
    mesh = ax.contourf(tt, jj, grid, levels=14, cmap="viridis")
    lines = ax.contour(tt, jj, grid, levels=7, colors="w", linewidths=0.7)
    ax.clabel(lines, fmt="%.0f", fontsize=7)
    fig.colorbar(mesh, ax=ax, label="experimental threshold (N)")
    plane = predict(summary["bound"], np.column_stack([tt.ravel(), jj.ravel()])).reshape(tt.shape)
    cs = ax.contour(tt, jj, plane, levels=6, colors="r", linestyles="--", linewidths=0.8)
    ax.clabel(cs, fmt="%.0f", fontsize=7)
    ax.plot([p["T"] for p in pts], [p["J"] for p in pts], "k.", ms=3)
    lost = [p for p in pts if not p["reached"]]
    if lost:
        ax.plot([p["T"] for p in lost], [p["J"] for p in lost], "rx", ms=8, label="not reached")
        ax.legend(fontsize=7, loc="upper right", framealpha=0.9)
    pad_t, pad_j = 0.03 * (ts[-1] - ts[0]), 0.03 * (js[-1] - js[0])
    ax.set_xlim(ts[0] - pad_t, ts[-1] + pad_t)
    ax.set_ylim(js[0] - pad_j, js[-1] + pad_j)
    ax.set_xlabel("T_des")
    ax.set_ylabel("J_des")
    ax.set_title(f"threshold ({_label(summary)}); red dashed: plane (38)", fontsize=9)


def _surface(ax, summary: dict[str, Any], *, fontsize: int = 9) -> None:
    ts, js, grid = _grid(summary)
    tt, jj = np.meshgrid(ts, js)
    ax.plot_surface(tt, jj, grid, cmap="viridis", edgecolor="k", linewidth=0.3, alpha=0.9)
    fit = summary["fit"]
    plane = predict(fit, np.column_stack([tt.ravel(), jj.ravel()])).reshape(tt.shape)
    ax.plot_wireframe(tt, jj, plane, color="r", linewidth=0.6, alpha=0.7)
    ax.set_xlabel("T", fontsize=fontsize)
    ax.set_ylabel("J", fontsize=fontsize)
    ax.set_zlabel("u_sat_min (N)", fontsize=fontsize)
    ax.view_init(elev=28, azim=55)
    ax.set_title(
        f"minimum saturation limit; red: fit (37) {fit['c0']:.1f} {fit['c1']:+.2f} T "
        f"{fit['c2']:+.2f} J, R2 {fit['r2']:.3f}",
        fontsize=fontsize,
    )


def plot_envelope(summary: dict[str, Any], path: str | Path) -> Path:
    """Fig. 1 two ways: contour map (with the plane (38)) beside the 3-D surface."""
    plt = _pyplot()
    fig = plt.figure(figsize=(12.0, 4.6))
    ax = fig.add_subplot(1, 2, 1)
    _contour(ax, fig, summary)
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    _surface(ax3, summary, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return Path(path)


def plot_surface(summary: dict[str, Any], path: str | Path) -> Path:
    """The 3-D surface of the threshold over (T, J) with the fitted plane, as Fig. 1."""
    plt = _pyplot()
    fig = plt.figure(figsize=(6.4, 5.2))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    _surface(ax, summary)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return Path(path)


def _residual_axes(ax, fitted, resid, color, clabel, fig, title):
    sc = ax.scatter(fitted, resid, c=color, cmap="viridis", s=18)
    ax.axhline(0.0, color="k", lw=0.8)
    fig.colorbar(sc, ax=ax, label=clabel)
    ax.set_xlabel("fit (N)")
    ax.set_ylabel("threshold - fit (N)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)


def plot_residuals(summary: dict[str, Any], path: str | Path) -> Path:
    """Residuals of (37): against the fit, and as a map over (T, J)."""
    plt = _pyplot()
    pts = [p for p in summary["points"] if p["reached"]]
    fit = summary["fit"]
    x = np.array([[p["T"], p["J"]] for p in pts])
    y = np.array([p["experimental"] for p in pts])
    fitted = predict(fit, x)
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4.0))
    _residual_axes(
        axes[0],
        fitted,
        y - fitted,
        x[:, 1],
        "J_des",
        fig,
        f"fit (37): R2 {fit['r2']:.3f}, max |residual| {fit['max_residual']:.2f} N",
    )
    ax = axes[1]
    lim = float(np.max(np.abs(y - fitted))) or 1.0
    sc = ax.scatter(x[:, 0], x[:, 1], c=y - fitted, cmap="coolwarm", vmin=-lim, vmax=lim, s=160)
    for (t, j), r in zip(x, y - fitted, strict=True):
        ax.annotate(f"{r:+.1f}", (t, j), ha="center", va="center", fontsize=6)
    fig.colorbar(sc, ax=ax, label="threshold - fit (N)")
    ax.set_xlabel("T_des")
    ax.set_ylabel("J_des")
    ax.set_title("residual of (37) over the grid", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return Path(path)


def plot_tracking(summary: dict[str, Any], path: str | Path) -> Path:
    """Fit (40): thresholds against the fit, and residuals by rate pair."""
    plt = _pyplot()
    pts = [p for p in summary["points"] if p["reached"]]
    fit = summary["fit"]
    x = np.array([[p["T0"], p["J0"], p["T_rate"], p["J_accel"]] for p in pts])
    y = np.array([p["experimental"] for p in pts])
    fitted = predict(fit, x)
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4.0))
    ax = axes[0]
    pairs = sorted({(p["rate_t"], p["rate_j"]) for p in pts})
    for pair in pairs:
        sel = np.array([(p["rate_t"], p["rate_j"]) == pair for p in pts])
        ax.plot(fitted[sel], y[sel], "o", ms=4, mfc="none", label=f"rates {pair[0]:g}, {pair[1]:g}")
    lim = [0.0, float(max(y.max(), fitted.max())) * 1.05]
    ax.plot(lim, lim, "k--", lw=0.8)
    shift = summary["bound"]["shift"]
    ax.plot(lim, [lim[0] + shift, lim[1] + shift], "r--", lw=0.8, label="conservative (40)")
    ax.set_xlabel("fit (40) (N)")
    ax.set_ylabel("experimental threshold (N)")
    ax.set_title(f"tracking fit (40), R2 {fit['r2']:.3f}", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    _residual_axes(
        axes[1],
        fitted,
        y - fitted,
        x[:, 1],
        "J0",
        fig,
        f"residual of (40): max |residual| {fit['max_residual']:.2f} N",
    )
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return Path(path)
