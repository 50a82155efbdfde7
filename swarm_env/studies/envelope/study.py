"""Sweeps of the envelope study: grid jobs, summaries, fits and output files.

Grid points run through :func:`swarm_env.studies.sweep.run_sweep` (process pool or
Ray, every point saved as it finishes, resumable). ``run_envelope`` writes
``envelope.{json,csv}`` and the figures; ``run_tracking_envelope`` writes
``tracking.{json,csv,png}``.
"""

from __future__ import annotations

import csv
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.errors import StaleResultError
from swarm_env.studies.envelope.config import (
    PAPER_COEFFICIENTS,
    EnvelopeConfig,
    TrackingConfig,
    grid_points,
    tracking_cases,
)
from swarm_env.studies.envelope.experiment import _regulation_job, _tracking_job
from swarm_env.studies.envelope.fit import conservative_bound, fit_linear, signs
from swarm_env.studies.sweep import SweepReport, run_sweep, write_json_atomic

__all__ = ["run_envelope", "run_tracking_envelope", "summarise_regulation", "summarise_tracking"]

_COMMON_COLUMNS = (
    "experimental",
    "exact",
    "diff",
    "rel_diff",
    "agrees",
    "experimental_median",
    "experimental_worst",
    "exact_median",
    "exact_worst",
    "pinv_bound",
    "median_bound",
    "q_bound",
    "min_distance",
    "settled_fraction",
    "reached",
    "monotone",
    "verified",
    "violations",
    "trials",
    "lp_s",
    "qp_s",
    "trial_s",
    "sim_s",
    "total_s",
)
REGULATION_COLUMNS = ("T", "J", "ring_estimate", *_COMMON_COLUMNS)
TRACKING_COLUMNS = ("T0", "J0", "rate_t", "rate_j", "T_rate", "J_accel", *_COMMON_COLUMNS)


def _key(prefix: str, *values: float) -> str:
    names = ("T", "J", "wt", "wj")
    return prefix + "".join(f"_{n}{v:.6g}" for n, v in zip(names, values, strict=False))


def _write_csv(path: Path, rows: list[dict[str, Any]], columns: tuple[str, ...]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in columns})
    tmp.replace(path)


def _prepare(out: str | Path, fresh: bool, prefix: str) -> Path:
    out = Path(out)
    if fresh:
        # Only this study's points: the other study may share the folder.
        for sub in ("results", "failed"):
            for path in (out / sub).glob(f"{prefix}_*.json"):
                path.unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    return out


def _sweep(jobs, fn, out, workers, ray, address, progress, desc) -> SweepReport:
    try:
        return run_sweep(
            jobs, fn, out, workers=workers, ray=ray, address=address, progress=progress, desc=desc
        )
    except StaleResultError as exc:
        raise StaleResultError(f"{exc} (or recompute with --fresh / fresh=True)") from None


def _agreement(points: list[dict[str, Any]], tol: float) -> dict[str, Any]:
    rel = np.array([p["rel_diff"] for p in points])
    worst = points[int(np.argmax(np.abs(rel)))]
    return {
        "max_rel_diff": float(np.max(np.abs(rel))),
        "median_rel_diff": float(np.median(np.abs(rel))),
        "max_rel_diff_initial_condition": float(max(p["max_rel_diff"] for p in points)),
        "max_abs_diff": float(max(abs(p["diff"]) for p in points)),
        "within": int(np.sum(np.abs(rel) <= tol)),
        "n": len(points),
        "tol": tol,
        "worst": {k: worst[k] for k in worst if k in ("T", "J", "T0", "J0", "rate_t", "rate_j")}
        | {"experimental": worst["experimental"], "exact": worst["exact"]},
    }


def _checks(points: list[dict[str, Any]]) -> dict[str, Any]:
    """Monotonicity, spread over initial conditions, closest pass."""
    spread = [
        (p["experimental_worst"] - p["experimental_median"]) / p["experimental_median"]
        for p in points
    ]
    return {
        "monotonicity": {
            "points_monotone": int(sum(p["monotone"] for p in points)),
            "points_verified": int(sum(p["verified"] for p in points)),
            "violations": int(sum(p["violations"] for p in points)),
            "trials": int(sum(p["trials"] for p in points)),
            "n": len(points),
        },
        "ic_spread": {
            "median": float(np.median(spread)),
            "max": float(np.max(spread)),
            "note": "(worst - median) / median of the experimental threshold over the "
            "initial conditions of a point",
        },
        "min_distance": float(min(p["min_distance"] for p in points)),
    }


def _timing(report: SweepReport, points: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "wall_s": report.wall_time_s,
        "computed": len(report.done),
        "loaded": len(report.skipped),
        **{
            name: float(sum(p[key] for p in points))
            for name, key in (
                ("cpu_s", "total_s"),
                ("sim_s", "sim_s"),
                ("trial_s", "trial_s"),
                ("qp_s", "qp_s"),
                ("lp_s", "lp_s"),
            )
        },
        # CPU time actually spent (wall per point includes waiting for a shared core)
        "process_s": (
            float(sum(p["process_s"] for p in points))
            if all("process_s" in p for p in points)
            else None
        ),
        "lp_calls": int(sum(p["lp_calls"] for p in points)),
        "qp_steps": int(sum(p["qp_steps"] for p in points)),
    }


def _fits(points, columns, fit_key="fit") -> dict[str, Any]:
    """Fits on the reached points and the conservative plane over every point."""
    out: dict[str, Any] = {}
    reached = [p for p in points if p["reached"]]
    if len(reached) < len(columns) + 1:
        return out
    x = np.array([[p[c] for c in columns] for p in reached])
    out[fit_key] = fit_linear(x, [p["experimental"] for p in reached])
    out[f"{fit_key}_exact"] = fit_linear(x, [p["exact"] for p in reached])
    out[f"{fit_key}_median"] = fit_linear(x, [p["experimental_median"] for p in reached])
    # Every point, reached or not, lies on or under the plane.
    x_all = np.array([[p[c] for c in columns] for p in points])
    cover = [max(p["experimental"], p["exact"]) for p in points]
    out["bound"] = conservative_bound(out[fit_key], x_all, cover)
    out["signs"] = signs(out[fit_key])
    return out


def summarise_regulation(
    config: EnvelopeConfig, report: SweepReport, keys: dict[str, tuple[float, float]]
) -> dict[str, Any]:
    """The content of ``envelope.json`` from a finished sweep."""
    points = [report.results[k] for k in keys if k in report.results]
    summary: dict[str, Any] = {
        "study": "regulation",
        "statistic": config.statistic,
        "initial_conditions": list(config.seeds),
        "points": points,
        "failed": [
            {"T": keys[k][0], "J": keys[k][1], "error": report.errors[k]} for k in report.failed
        ],
        "unreached": [
            {"T": p["T"], "J": p["J"], "settled_fraction": p["settled_fraction"]}
            for p in points
            if not p["reached"]
        ],
        "fit_points": f"reached points; the {config.statistic} experimental threshold over "
        f"{config.initial_conditions} initial conditions",
        "bound_covers": f"max(experimental, exact), {config.statistic} over the initial "
        "conditions, at every point",
        "paper": PAPER_COEFFICIENTS,
        "config": config.to_dict(),
        "params": config.params.to_dict(),
        "gains": asdict(config.gains),
    }
    summary.update(_fits(points, ("T", "J")))
    if points:
        summary["agreement"] = _agreement(points, config.agreement_tol)
        summary.update(_checks(points))
    summary["timing"] = _timing(report, points)
    return summary


def summarise_tracking(
    config: TrackingConfig, report: SweepReport, keys: dict[str, tuple[float, ...]]
) -> dict[str, Any]:
    """The content of ``tracking.json`` from a finished sweep."""
    points = [report.results[k] for k in keys if k in report.results]
    summary: dict[str, Any] = {
        "study": "tracking",
        "statistic": config.statistic,
        "initial_conditions": list(config.seeds),
        "regressors": ["T0", "J0", "T_rate (peak T_des')", "J_accel (peak J_des'')"],
        "points": points,
        "failed": [
            dict(zip(("T0", "J0", "rate_t", "rate_j"), keys[k], strict=True))
            | {"error": report.errors[k]}
            for k in report.failed
        ],
        "unreached": [
            {"T0": p["T0"], "J0": p["J0"], "rate_t": p["rate_t"], "rate_j": p["rate_j"]}
            for p in points
            if not p["reached"]
        ],
        "paper": {**PAPER_COEFFICIENTS, "note": "c3, c4 not published"},
        "config": config.to_dict(),
        "params": config.params.to_dict(),
        "gains": asdict(config.gains),
    }
    summary.update(_fits(points, ("T0", "J0", "T_rate", "J_accel")))
    reached = [p for p in points if p["reached"]]
    if len(reached) >= 3:
        x = np.array([[p["T0"], p["J0"]] for p in reached])
        summary["fit_offsets_only"] = fit_linear(x, [p["experimental"] for p in reached])
    if points:
        summary["agreement"] = _agreement(points, config.agreement_tol)
        summary.update(_checks(points))
    summary["timing"] = _timing(report, points)
    return summary


def run_envelope(
    config: EnvelopeConfig,
    out: str | Path,
    *,
    workers: int | None = None,
    ray: bool = False,
    address: str | None = None,
    progress: bool = True,
    fresh: bool = False,
    plot: bool = True,
) -> dict[str, Any]:
    """Sweep the regulation grid, fit (37), write ``envelope.{csv,json}`` and figures.

    Parameters
    ----------
    config : EnvelopeConfig
    out : path
        Output folder; per-point results go to ``out/results`` (resumable).
    workers, ray, address, progress
        See :func:`swarm_env.studies.sweep.run_sweep`.
    fresh : bool
        Delete stored per-point results first (otherwise finished points are reused).
    plot : bool
        Write ``envelope.png`` (contour map and 3-D surface), ``envelope-surface.png``
        and ``envelope-residuals.png``.

    Returns
    -------
    dict
        The content of ``envelope.json`` plus ``files`` (name -> path).
    """
    out = _prepare(out, fresh, "reg")
    keys = {_key("reg", t, j): (t, j) for t, j in grid_points(config)}
    cfg = config.to_dict()
    jobs = [(k, {"T": t, "J": j, "config": cfg}) for k, (t, j) in keys.items()]
    report = _sweep(jobs, _regulation_job, out, workers, ray, address, progress, "envelope")
    summary = summarise_regulation(config, report, keys)
    files = {"json": out / "envelope.json", "csv": out / "envelope.csv"}
    _write_csv(files["csv"], summary["points"], REGULATION_COLUMNS)
    if plot and "fit" in summary:
        import swarm_env.studies.envelope.plots as plots  # matplotlib only when plotting

        files["png"] = plots.plot_envelope(summary, out / "envelope.png")
        files["surface"] = plots.plot_surface(summary, out / "envelope-surface.png")
        files["residuals"] = plots.plot_residuals(summary, out / "envelope-residuals.png")
    summary["files"] = {k: str(v) for k, v in files.items()}
    write_json_atomic(files["json"], summary)
    return summary


def run_tracking_envelope(
    config: TrackingConfig,
    out: str | Path,
    *,
    workers: int | None = None,
    ray: bool = False,
    address: str | None = None,
    progress: bool = True,
    fresh: bool = False,
    plot: bool = True,
) -> dict[str, Any]:
    """Sweep sinusoidal references around the grid, fit (40), write ``tracking.{csv,json,png}``.

    One case per grid point and rate pair; the fit of (40) is over the cases'
    thresholds with regressors T0, J0, peak T_des' and peak J_des''.

    Returns
    -------
    dict
        The content of ``tracking.json`` plus ``files``.
    """
    out = _prepare(out, fresh, "trk")
    keys = {_key("trk", *case): case for case in tracking_cases(config)}
    cfg = config.to_dict()
    jobs = [
        (k, {"T": t, "J": j, "rate_t": a, "rate_j": b, "config": cfg})
        for k, (t, j, a, b) in keys.items()
    ]
    report = _sweep(jobs, _tracking_job, out, workers, ray, address, progress, "tracking")
    summary = summarise_tracking(config, report, keys)
    files = {"json": out / "tracking.json", "csv": out / "tracking.csv"}
    _write_csv(files["csv"], summary["points"], TRACKING_COLUMNS)
    if plot and "fit" in summary:
        import swarm_env.studies.envelope.plots as plots  # matplotlib only when plotting

        files["png"] = plots.plot_tracking(summary, out / "tracking.png")
    summary["files"] = {k: str(v) for k, v in files.items()}
    write_json_atomic(files["json"], summary)
    return summary
