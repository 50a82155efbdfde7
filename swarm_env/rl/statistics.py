"""Episode metrics and their statistics: the numbers of a paired comparison.

Metrics (per episode)
---------------------
The series are the states each action was taken at, ``t_k = k dt`` for the ``K``
steps of the episode (as ``run_wmr_circle`` records its ticks), so on the robot env
the expert's numbers are those of :func:`swarm_env.studies.wmr_circle.wmr_metrics` for the same seed
and duration:

``return``            sum of the env's rewards (default weights)
``center_rmse``       RMS of |xbar - xbar_des| over the second half, ``t >= t_{K-1}/2``, m
                      (``center_rmse_steady`` of ``wmr_metrics``)
``temperature_error`` max |T - T_des| over the last quarter (steps ``floor(0.75 K)`` on)
                      (``temperature_steady_error`` of ``swarm_metrics``)
``potential_error``   max |J - J_des| over the last quarter, m^2
                      (``potential_steady_error``)
``effort``            sum_k sum_i |u_i|^2 dt, the integral of the squared force, N^2 s
``saturated_steps``   steps whose force reached the bound (``info["saturated"]``)
``infeasible_steps``  steps whose allocation missed ``B u = nu`` (``info["infeasible"]``)
``collisions``        steps ending in a collision (``info["collision"]``; it terminates)
``steps``             steps run (fewer than asked when the episode terminated)
``success``           1 if the episode ran all its steps without termination and
                      center_rmse <= 0.25 m, temperature_error <= 0.25 T_des and
                      potential_error <= 0.1 J_des (:class:`SuccessCriteria`), else 0

Aggregates are the mean over episodes +- the half-width of the 95 % Student-t
confidence interval, ``t_{0.975, N-1} s / sqrt(N)`` (s the sample standard deviation;
undefined, written as NaN / "-", for N = 1).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from swarm_env.rl.records import EpisodeRecord

__all__ = [
    "METRICS",
    "SuccessCriteria",
    "confidence_interval",
    "episode_metrics",
    "paired_differences",
    "summarize",
]

#: (key, column label, better: +1 higher / -1 lower) of each metric, in table order.
METRICS: tuple[tuple[str, str, int], ...] = (
    ("return", "return", +1),
    ("center_rmse", "center RMSE [m]", -1),
    ("temperature_error", "T err", -1),
    ("potential_error", "J err [m²]", -1),
    ("effort", "effort [N²s]", -1),
    ("saturated_steps", "sat. steps", -1),
    ("infeasible_steps", "infeas. steps", -1),
    ("collisions", "collisions", -1),
    ("steps", "steps", +1),
    ("success", "success", +1),
)


@dataclass(frozen=True)
class SuccessCriteria:
    """Thresholds of a successful episode (see the module doc).

    Attributes
    ----------
    center_rmse : float, m
    temperature_fraction : float
        Of T_des.
    potential_fraction : float
        Of J_des.
    """

    center_rmse: float = 0.25
    temperature_fraction: float = 0.25
    potential_fraction: float = 0.1


def episode_metrics(
    rec: EpisodeRecord,
    *,
    temperature_target: float,
    potential_target: float,
    dt: float,
    max_steps: int,
    success: SuccessCriteria = SuccessCriteria(),
) -> dict[str, Any]:
    """The metrics of one episode (definitions in the module doc)."""
    k = len(rec.t)
    half = rec.t >= rec.t[-1] / 2.0
    start = min(k - 1, int(math.floor(k * 0.75)))
    center = float(np.sqrt(np.mean(rec.center_error[half] ** 2)))
    t_err = float(np.max(np.abs(rec.temperature[start:] - temperature_target)))
    j_err = float(np.max(np.abs(rec.potential[start:] - potential_target)))
    ok = (
        not rec.terminated
        and k >= max_steps
        and center <= success.center_rmse
        and t_err <= success.temperature_fraction * temperature_target
        and j_err <= success.potential_fraction * potential_target
    )
    return {
        "return": float(np.sum(rec.reward)),
        "center_rmse": center,
        "temperature_error": t_err,
        "potential_error": j_err,
        "effort": float(np.sum(rec.u_effort) * dt),
        "saturated_steps": int(np.sum(rec.saturated)),
        "infeasible_steps": int(np.sum(rec.infeasible)),
        "collisions": int(np.sum(rec.collision)),
        "steps": int(k),
        "success": int(ok),
        "terminated": bool(rec.terminated),
        "termination": rec.termination,
    }


def confidence_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float]:
    """Mean and half-width of the Student-t confidence interval (NaN for one value)."""
    from scipy import stats

    x = np.asarray(values, dtype=float)
    mean = float(np.mean(x))
    if len(x) < 2:
        return mean, math.nan
    sem = float(np.std(x, ddof=1)) / math.sqrt(len(x))
    return mean, float(stats.t.ppf(0.5 + level / 2.0, len(x) - 1)) * sem


def summarize(records: Sequence[EpisodeRecord]) -> dict[str, Any]:
    """Mean (column ``<metric>``) and 95 % CI half-width (``<metric>_ci95``) of every
    metric over ``records`` (one policy)."""
    row: dict[str, Any] = {
        "policy": records[0].policy,
        "env_id": records[0].env_id,
        "action_mode": records[0].action_mode,
        "episodes": len(records),
    }
    for key, _, _ in METRICS:
        mean, ci = confidence_interval([r.metrics[key] for r in records])
        row[key] = mean
        row[f"{key}_ci95"] = ci
    return row


def paired_differences(
    records: Sequence[EpisodeRecord], baseline: Sequence[EpisodeRecord], key: str
) -> tuple[float, float]:
    """Mean and 95 % CI half-width of ``records - baseline`` per episode for metric ``key``."""
    diff = [r.metrics[key] - b.metrics[key] for r, b in zip(records, baseline, strict=True)]
    return confidence_interval(diff)
