"""The ``wmr-circle`` task on the swarm model alone (no engine): one seed's metrics.

``energetic-swarm seeds point-mass --members M`` runs it through the seed sweep, for the
swarm sizes the robots cannot reach in reasonable time (hundreds to a thousand members):
the same task posed per member (:class:`~swarm_env.scenarios.scaling.MemberScale`), the
same safe allocation, the same metrics' definitions as the robot runs ("steady": the
last half for the center, the last quarter for T and J), and the closest pair of
members at every control tick against the barrier's distance D.
"""

from __future__ import annotations

import time
from collections import Counter
from typing import Any

import numpy as np

from swarm_env.core.neighbours import closest_distance
from swarm_env.scenarios.wmr_circle import WmrConfig, build_simulation

__all__ = ["run_point_mass"]


def run_point_mass(config: WmrConfig) -> dict[str, Any]:
    """Run ``config``'s task on the swarm model for ``config.duration`` s; the metrics.

    Returns
    -------
    dict
        ``center_rmse_steady`` (m), ``temperature_steady_error``,
        ``potential_steady_error`` (m^2) and ``potential_steady_error_relative``
        (/ J_des), ``min_member_distance`` (m, every tick), ``barrier_distance`` (D),
        ``allocation_status_counts``, ``allocation_infeasible_steps``,
        ``allocation_overridden_steps``, ``realtime_factor``.
    """
    sim = build_simulation(config)
    sim.reset(*config.initial_state(np.random.default_rng(config.seed)))
    ticks = int(round(config.duration * config.loop.control_hz))
    t, temp, pot, center, closest, status = [], [], [], [], [], Counter()
    wall0 = time.perf_counter()
    for _ in range(ticks):
        rec = sim.step()
        out = rec.evaluation.outputs
        t.append(rec.t)
        temp.append(out.temperature)
        pot.append(out.potential)
        center.append(float(np.linalg.norm(rec.control.center_error)))
        closest.append(closest_distance(sim.x))
        status[rec.allocation.status] += 1
    wall = time.perf_counter() - wall0
    t = np.array(t)
    half, quarter = t >= t[-1] / 2, t >= 0.75 * t[-1]
    j_err = float(np.max(np.abs(np.array(pot)[quarter] - config.potential_target)))
    return {
        "center_rmse_steady": float(np.sqrt(np.mean(np.square(center)[half]))),
        "temperature_steady_error": float(
            np.max(np.abs(np.array(temp)[quarter] - config.temperature_target))
        ),
        "potential_steady_error": j_err,
        "potential_steady_error_relative": j_err / config.potential_target,
        "min_member_distance": float(np.min(closest)),
        "barrier_distance": None if config.safety is None else config.safety.distance,
        "allocation_status_counts": dict(sorted(status.items())),
        "allocation_infeasible_steps": int(status.get("infeasible", 0)),
        "allocation_overridden_steps": int(status.get("overridden", 0)),
        "realtime_factor": ticks / config.loop.control_hz / wall if wall > 0 else None,
    }
