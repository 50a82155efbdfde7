"""The robustness study: each fault of :mod:`swarm_env.robots.faults` alone, over levels and seeds.

``energetic-swarm robustness --out DIR`` runs ``wmr-circle`` for every fault at every
level of :data:`FAULTS` on every seed through the resumable sweep runner
(:func:`~swarm_env.studies.sweep.run_sweep`: processes or Ray), then writes

* ``DIR/robustness.csv``: one row per (fault, level, seed), one column per metric;
* ``DIR/summary.json`` and ``DIR/summary.md``: per fault and level the median and the
  worst seed of the center RMSE, the T and J errors relative to their targets and the
  robots' closest pair, and the seeds that collided;
* ``DIR/robustness-<fault>.png``: those four against the level, median and worst.

A fault's level "off" (no noise, no delay, factor 1, no failure) is the same run for every
fault, so it runs once per seed (key ``baseline-seed-S``). The failure's level is the
number of robots that fail: robot ``seed mod M`` at :data:`FAIL_TIME`. After a failure the
metrics are those of the robots still running, against the task posed for them (J_des
retargeted per member). ``--quick`` is a small version (2 s runs on seed 0, the failure at
1 s, each fault off and at its harshest level) that checks the pipeline end to end.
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
from swarm_env.scenarios.wmr_circle import BASE_MEMBERS
from swarm_env.studies.seeds import run_seed_job
from swarm_env.studies.sweep import SweepReport, run_sweep, write_json_atomic
from swarm_env.validation import check_options, integer, positive_float

__all__ = ["FAIL_TIME", "FAULTS", "QUICK", "Robustness", "fault_settings", "run_robustness"]

#: Levels of each fault; the first is "off", the last the harshest. Noise in m (and m/s),
#: delay in physics steps (1/240 s), friction and mass as factors on every robot, failure
#: as the number of robots that fail.
FAULTS: dict[str, tuple[float, ...]] = {
    "sensor_noise": (0.0, 0.01, 0.02, 0.05),
    "actuation_delay": (0, 1, 2, 4),
    "friction": (1.0, 1.5, 0.75, 0.5),
    "mass": (1.0, 0.7, 1.15, 1.3),
    "failure": (0, 1),
}
#: The unit of each fault's level, for tables and plots.
UNITS = {
    "sensor_noise": "sigma (m, m/s)", "actuation_delay": "delay (physics steps of 1/240 s)",
    "friction": "tyre friction factor", "mass": "mass factor",
    "failure": "robots failed (robot seed mod M)",
}  # fmt: skip
#: When the failing robot stops, s.
FAIL_TIME = 10.0
#: The study's run length, s.
DURATION = 30.0
#: ``--quick``: (duration s, failure time s, seeds) and each fault off and at its last level.
QUICK = (2.0, 1.0, "0")

#: The metrics kept per run, and whether a larger value is worse.
METRICS: dict[str, bool] = {
    "center_rmse_steady": True,
    "temperature_error_relative": True,
    "potential_steady_error_relative": True,
    "min_robot_distance": False,
    "robot_collisions": True,
    "temperature_steady_error": True,
    "potential_steady_error": True,
    "robot_tracking_rmse": True,
    "robot_tracking_max": True,
    "allocation_overridden_steps": True,
    "allocation_infeasible_steps": True,
    "wheel_saturation_steps": True,
    "realtime_factor": False,
}
#: The four plotted per fault, with their labels and the issue's targets.
PLOTTED = (
    ("center_rmse_steady", "center RMSE, last half (m)", 0.1),
    ("temperature_error_relative", "T error / T_des, last quarter", 0.3),
    ("potential_steady_error_relative", "J error / J_des, last quarter", 0.15),
    ("min_robot_distance", "closest robots (m)", 0.5),
)


def _is_off(fault: str, level: float) -> bool:
    return level == FAULTS[fault][0]


def fault_settings(fault: str, level: float, seed: int, fail_time: float = FAIL_TIME) -> dict:
    """The ``wmr-circle`` settings of ``fault`` at ``level`` on ``seed`` (``{}`` when off).

    Raises
    ------
    InvalidValueError
        For an unknown fault.
    """
    if fault not in FAULTS:
        raise InvalidValueError(f"fault must be one of {list(FAULTS)}, got {fault!r}")
    if _is_off(fault, level):
        return {}
    if fault == "sensor_noise":
        return {"sensor_noise": float(level)}
    if fault == "actuation_delay":
        return {"actuation_delay": int(level)}
    if fault in ("friction", "mass"):
        return {f"{fault}_range": [float(level), float(level)]}
    failing = [[(seed + k) % BASE_MEMBERS, float(fail_time)] for k in range(int(level))]
    return {"robot_failure": failing}


def _key(fault: str, level: float, seed: int) -> str:
    return f"baseline-seed-{seed}" if _is_off(fault, level) else f"{fault}={level:g}-seed-{seed}"


def _parse_faults(faults: list[str] | None) -> list[str]:
    chosen = list(FAULTS) if faults is None else list(faults)
    check_options("robustness fault", chosen, FAULTS)
    if not chosen:
        raise InvalidValueError(f"faults must name at least one of {list(FAULTS)}")
    return chosen


def _row(result: dict[str, Any]) -> dict[str, Any]:
    row = {k: result.get(k) for k in METRICS if k != "temperature_error_relative"}
    t_err = result.get("temperature_steady_error")
    row["temperature_error_relative"] = None if t_err is None else t_err / 1.0  # T_des = 1
    return row


@dataclass
class Robustness:
    """What :func:`run_robustness` did: the sweep report, the rows, the summary, the files."""

    report: SweepReport
    rows: list[dict[str, Any]]
    summary: dict[str, Any]
    files: dict[str, str]


def summarize(rows: list[dict[str, Any]], faults: list[str]) -> dict[str, Any]:
    """Per fault and level: median and worst (with its seed) of every metric, and the
    seeds with a robot collision."""
    out: dict[str, Any] = {}
    for fault in faults:
        levels = []
        for level in FAULTS[fault]:
            mine = [r for r in rows if r["fault"] == fault and r["level"] == level]
            if not mine:
                continue
            entry: dict[str, Any] = {"level": level, "seeds": len(mine)}
            for key, larger_is_worse in METRICS.items():
                pairs = [(r["seed"], r.get(key)) for r in mine]
                pairs = [(s, float(v)) for s, v in pairs if v is not None and math.isfinite(v)]
                if not pairs:
                    continue
                vals = np.array([v for _, v in pairs])
                k = int(np.argmax(vals)) if larger_is_worse else int(np.argmin(vals))
                entry[key] = {
                    "median": float(np.median(vals)), "worst": float(vals[k]),
                    "worst_seed": int(pairs[k][0]),
                }  # fmt: skip
            entry["collided_seeds"] = sorted(
                r["seed"] for r in mine if (r.get("robot_collisions") or 0) > 0
            )
            levels.append(entry)
        out[fault] = {"unit": UNITS[fault], "levels": levels}
    return out


def _markdown(summary: dict[str, Any], settings: dict[str, Any]) -> str:
    lines = [f"Robustness study, settings {json.dumps(settings)}", ""]
    for fault, data in summary.items():
        lines += [
            f"## {fault} ({data['unit']})",
            "",
            "| level | seeds | center RMSE (m) median / worst | T err / T_des median / worst "
            "| J err / J_des median / worst | closest (m) median / worst | collided seeds |",
            "|---:|---:|---|---|---|---|---|",
        ]
        for e in data["levels"]:
            cells = [f"{e['level']:g}", str(e["seeds"])]
            for key, _, _ in PLOTTED:
                v = e.get(key)
                text = f"{v['median']:.3g} / {v['worst']:.3g} ({v['worst_seed']})" if v else "-"
                cells.append(text)
            cells.append(", ".join(map(str, e["collided_seeds"])) or "none")
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def _plot(fault: str, data: dict[str, Any], path: Path) -> Path:
    import matplotlib.pyplot as plt

    from swarm_env.output import plots  # noqa: F401  (selects the Agg backend)

    levels = data["levels"]
    x = [e["level"] for e in levels]
    order = np.argsort(x)
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.4))
    for ax, (key, label, target) in zip(axes, PLOTTED, strict=True):
        med = np.array([levels[i].get(key, {}).get("median", np.nan) for i in order])
        worst = np.array([levels[i].get(key, {}).get("worst", np.nan) for i in order])
        xs = np.array(x)[order]
        ax.plot(xs, med, "o-", label="median")
        ax.plot(xs, worst, "s--", color="C3", label="worst seed")
        ax.axhline(target, color="k", lw=0.8, ls=":",
                   label="collision" if key == "min_robot_distance" else "target")  # fmt: skip
        ax.set_xlabel(data["unit"])
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"wmr-circle under {fault}: {levels[0]['seeds']} seeds per level")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _write(out_dir: Path, rows, summary, settings, faults) -> dict[str, str]:
    csv_path = out_dir / "robustness.csv"
    with csv_path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["fault", "level", "seed", *METRICS])
        for r in rows:
            writer.writerow([r["fault"], r["level"], r["seed"], *(r.get(k) for k in METRICS)])
    files = {"csv": str(csv_path)}
    files["summary_json"] = str(
        write_json_atomic(out_dir / "summary.json", {"settings": settings, "faults": summary})
    )
    md = out_dir / "summary.md"
    md.write_text(_markdown(summary, settings))
    files["summary_md"] = str(md)
    for fault in faults:
        if summary[fault]["levels"]:
            path = out_dir / f"robustness-{fault}.png"
            files[f"plot_{fault}"] = str(_plot(fault, summary[fault], path))
    return files


def run_robustness(
    out_dir: str | Path,
    seeds: list[int],
    *,
    faults: list[str] | None = None,
    quick: bool = False,
    duration: float | None = None,
    workers: int | None = None,
    ray: bool = False,
    address: str | None = None,
    progress: bool = True,
) -> Robustness:
    """Run every fault of ``faults`` (default all of :data:`FAULTS`) at every level on
    every seed (resumable) and write the CSV, the summary and the plots.

    Parameters
    ----------
    out_dir : path
        Study folder (``results/`` per run, then the files above).
    seeds : list of int
    faults : list of str, optional
        Names from :data:`FAULTS`.
    quick : bool
        Each fault off and at its harshest (last) level only, runs of :data:`QUICK` seconds with
        the failure at its time (``seeds`` as given).
    duration : float, optional
        Run length, s (default 30, or the quick one); the failure time must lie inside.
    workers, ray, address, progress
        As for :func:`~swarm_env.studies.sweep.run_sweep`.

    Raises
    ------
    InvalidValueError
        For an unknown fault, no seeds, or a duration that does not contain the failure.
    """
    chosen = _parse_faults(faults)
    if not seeds:
        raise InvalidValueError("seeds must not be empty")
    for s in seeds:
        integer("seed", s, 0)
    quick_duration, quick_fail, _ = QUICK
    length = positive_float("duration", duration) if duration is not None else (
        quick_duration if quick else DURATION)  # fmt: skip
    fail_time = quick_fail if quick else FAIL_TIME
    if "failure" in chosen and length <= fail_time:
        raise InvalidValueError(
            f"duration={length:g} s does not contain the failure at {fail_time:g} s"
        )
    plan: list[tuple[str, float, int, str]] = []
    jobs: dict[str, dict[str, Any]] = {}
    for fault in chosen:
        levels = FAULTS[fault]
        for level in (levels[0], levels[-1]) if quick else levels:
            for seed in seeds:
                key = _key(fault, level, seed)
                plan.append((fault, level, seed, key))
                params = {"scenario": "wmr-circle", "seed": int(seed), "duration": length}
                jobs[key] = {**params, **fault_settings(fault, level, seed, fail_time)}
    out = Path(out_dir)
    report = run_sweep(
        list(jobs.items()), run_seed_job, out, workers=workers, ray=ray, address=address,
        progress=progress, desc="robustness",
    )  # fmt: skip
    rows = [
        {"fault": f, "level": lvl, "seed": s, **_row(report.results[k])}
        for f, lvl, s, k in plan
        if k in report.results
    ]
    settings = {"seeds": seeds, "duration": length, "fail_time": fail_time, "quick": quick}
    summary = summarize(rows, chosen)
    files = _write(out, rows, summary, settings, chosen) if rows else {}
    return Robustness(report, rows, summary, files)
