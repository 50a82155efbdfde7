"""Seed sweeps: one scenario over a range of seeds, resumable, with a distribution summary.

``energetic-swarm seeds wmr-circle --seeds 0-99 --out DIR`` runs every seed through the
resumable sweep runner (:func:`swarm_env.studies.sweep.run_sweep`: local processes or
Ray), then writes

* ``DIR/seeds.csv``: one row per seed, one column per metric;
* ``DIR/summary.json`` and ``DIR/summary.md``: per metric the median, the 95th
  percentile and the worst seed's value ("worst" is the largest value of an error or
  count and the smallest of a distance; the percentile is taken on the bad side, i.e.
  the 5th percentile of a distance).

A job's parameters are its settings (JSON), so resuming with other settings is refused
(:class:`~swarm_env.errors.StaleResultError`): use a new folder.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.errors import InvalidValueError
from swarm_env.scenarios.wmr_circle import ALLOCATIONS, FAULT_SETTINGS
from swarm_env.scenarios.wmr_circle import SETTINGS as WMR_SETTINGS
from swarm_env.studies.sweep import SweepReport, run_sweep, write_json_atomic
from swarm_env.validation import check_options, choice, integer

__all__ = [
    "METRICS",
    "SCENARIOS",
    "SeedSweep",
    "parse_seeds",
    "run_seed_job",
    "run_seeds",
    "summarize",
]

SCENARIOS = ("wmr-circle", "point-mass")

#: Metrics of a seed row and whether a larger value is worse (True) or better (False).
METRICS: dict[str, bool] = {
    "center_rmse_steady": True,
    "temperature_steady_error": True,
    "potential_steady_error": True,
    "potential_steady_error_relative": True,
    "min_member_distance": False,
    "robot_tracking_rmse": True,
    "robot_tracking_max": True,
    "min_robot_distance": False,
    "robot_collisions": True,
    "max_abs_u_transient": True,
    "max_abs_u_steady": True,
    "allocation_infeasible_steps": True,
    "allocation_overridden_steps": True,
    "allocation_infeasible_steps_steady": True,
    "max_allocation_residual": True,
    "max_inequality_violation": True,
    "max_shortfall_center_steady": True,
    "max_shortfall_temperature_steady": True,
    "max_shortfall_potential_steady": True,
    "safety_steps": True,
    "wheel_saturation_steps": True,
    "model_temperature_steady_error": True,
    "model_potential_steady_error": True,
    "realtime_factor": False,
}

#: Settings a sweep may override, and their checks (see ``energetic-swarm seeds -h``).
SETTINGS = tuple(k for k in WMR_SETTINGS if k not in ("seed", "safety"))


def parse_seeds(text: str) -> list[int]:
    """Seeds from ``"0-99"``, ``"3"`` or ``"0-9,20,30-31"`` (ranges inclusive, no repeats).

    Raises
    ------
    InvalidValueError
        For anything else, or a repeated seed.
    """
    ranges: list[tuple[int, int]] = []
    try:
        for part in str(text).split(","):
            lo, _, hi = part.strip().partition("-")
            ranges.append((int(lo), int(hi) if hi else int(lo)))
    except ValueError:
        ranges = []  # not integers: refused below
    if not ranges or any(a < 0 or b < a for a, b in ranges):
        raise InvalidValueError(
            f"seeds must look like '0-99', '7' or '0-9,20' (non-negative, ranges low-high), "
            f"got {text!r}"
        )
    seeds = [seed for a, b in ranges for seed in range(a, b + 1)]
    if len(set(seeds)) != len(seeds):
        raise InvalidValueError(f"seeds {text!r} repeat a seed")
    return seeds


def _wmr_config(params: dict[str, Any]):
    """The :class:`WmrConfig` of one job's parameters (its seed and settings)."""
    from swarm_env.scenarios.wmr_circle import WmrConfig

    settings = {k: v for k, v in params.items() if k not in ("scenario", "seed")}
    return WmrConfig(seed=int(params["seed"])).with_settings(**settings)


def run_seed_job(params: dict[str, Any]) -> dict[str, Any]:
    """One seed of a sweep (top-level, so worker processes can unpickle it)."""
    if params.get("scenario") == "point-mass":
        from swarm_env.studies.point_mass import run_point_mass

        m = run_point_mass(_wmr_config(params))
    else:
        from swarm_env.studies.wmr_circle import run_wmr_circle

        m = run_wmr_circle(_wmr_config(params), None, video=None).metrics
    row = {key: m.get(key) for key in METRICS}
    row["allocation_status_counts"] = m.get("allocation_status_counts")
    return row


@dataclass
class SeedSweep:
    """What :func:`run_seeds` did: the sweep report, the rows and the summary."""

    report: SweepReport
    rows: dict[int, dict[str, Any]]
    summary: dict[str, dict[str, float]]
    files: dict[str, str]


def summarize(rows: dict[int, dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Median, 95th percentile (bad side) and worst value of every metric over the seeds.

    Returns
    -------
    dict
        metric -> ``{"median", "p95", "worst", "worst_seed", "seeds"}``; metrics without
        values are left out.
    """
    out: dict[str, dict[str, float]] = {}
    for key, larger_is_worse in METRICS.items():
        pairs = [(s, r.get(key)) for s, r in sorted(rows.items())]
        pairs = [(s, float(v)) for s, v in pairs if v is not None and math.isfinite(float(v))]
        if not pairs:
            continue
        seeds, values = zip(*pairs, strict=True)
        arr = np.array(values)
        k = int(np.argmax(arr)) if larger_is_worse else int(np.argmin(arr))
        out[key] = {
            "median": float(np.median(arr)),
            "p95": float(np.percentile(arr, 95 if larger_is_worse else 5)),
            "worst": float(arr[k]),
            "worst_seed": int(seeds[k]),
            "seeds": len(arr),
        }
    return out


def _write(out_dir: Path, rows: dict[int, dict[str, Any]], summary: dict, settings: dict):
    csv_path = out_dir / "seeds.csv"
    with csv_path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["seed", *METRICS])
        for seed, row in sorted(rows.items()):
            writer.writerow([seed, *(row.get(k) for k in METRICS)])
    json_path = write_json_atomic(out_dir / "summary.json", {"settings": settings, **summary})
    lines = [
        f"Seeds {min(rows)}-{max(rows)} ({len(rows)} runs), settings {json.dumps(settings)}",
        "",
        "| metric | median | p95 (bad side) | worst | worst seed |",
        "|---|---:|---:|---:|---:|",
    ]
    for key, s in summary.items():
        lines.append(
            f"| {key} | {s['median']:.4g} | {s['p95']:.4g} | {s['worst']:.4g} | {s['worst_seed']} |"
        )
    md_path = out_dir / "summary.md"
    md_path.write_text("\n".join(lines) + "\n")
    return {"csv": str(csv_path), "summary_json": str(json_path), "summary_md": str(md_path)}


def run_seeds(
    scenario: str,
    seeds: list[int],
    out_dir: str | Path,
    *,
    settings: dict[str, Any] | None = None,
    workers: int | None = None,
    ray: bool = False,
    address: str | None = None,
    progress: bool = True,
) -> SeedSweep:
    """Run ``scenario`` for every seed (resumable) and write the CSV and the summary.

    Parameters
    ----------
    scenario : {"wmr-circle", "point-mass"}
        The robot run, or its task on the swarm model alone
        (:func:`~swarm_env.studies.point_mass.run_point_mass`).
    seeds : list of int
    out_dir : path
        Sweep folder (``results/`` per seed, then ``seeds.csv``, ``summary.*``).
    settings : dict, optional
        Overrides of the defaults: ``duration`` (s), ``window`` (s), ``kp``, ``kd``,
        ``tracker_hz``, ``allocation`` (``"safe"`` or ``"plain"``), and for the safe
        allocation the barrier's ``approach_rate`` (1/s) and the grip limit ``forward``
        (m/s^2, 0 for none) of :class:`~swarm_env.core.safety.SafetyConfig`; for
        ``wmr-circle`` the faults of :meth:`WmrConfig.with_settings` (``sensor_noise``,
        ``actuation_delay``, ``friction_range``, ``mass_range``, ``robot_failure``,
        ``domain_randomization``, ``fault_seed``).
    workers, ray, address, progress
        As for :func:`~swarm_env.studies.sweep.run_sweep`.
    """
    choice("scenario", scenario, SCENARIOS)
    settings = dict(settings or {})
    check_options("seed sweep", settings, SETTINGS)
    faults = sorted(k for k in settings if k in FAULT_SETTINGS)
    if scenario == "point-mass" and faults:
        raise InvalidValueError(
            f"{faults} are faults of the robots: they apply to wmr-circle, not to point-mass "
            "(the swarm model alone)"
        )
    if "allocation" in settings:
        choice("allocation", settings["allocation"], ALLOCATIONS)
    if not seeds:
        raise InvalidValueError("seeds must not be empty")
    for s in seeds:
        integer("seed", s, 0)
    _wmr_config({"seed": seeds[0], **settings})  # invalid settings fail here, not in jobs
    jobs = [(f"seed-{s}", {"scenario": scenario, "seed": int(s), **settings}) for s in seeds]
    out_dir = Path(out_dir)
    report = run_sweep(
        jobs, run_seed_job, out_dir, workers=workers, ray=ray, address=address,
        progress=progress, desc=f"{scenario} seeds",
    )  # fmt: skip
    rows = {int(k.split("-", 1)[1]): v for k, v in report.results.items()}
    summary = summarize(rows) if rows else {}
    files = _write(out_dir, rows, summary, {"scenario": scenario, **settings}) if rows else {}
    return SeedSweep(report, rows, summary, files)
