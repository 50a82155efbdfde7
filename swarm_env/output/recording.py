"""Time series of a run and the metrics computed from them.

A :class:`Recorder` collects one row per control step; :func:`swarm_metrics`
turns the arrays into the numbers written to ``metrics.json``. Keeping the two
apart means a run that fails half-way still yields the metrics of what it
finished.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.core.simulation import StepRecord

__all__ = ["Recorder", "swarm_metrics", "write_json"]


class Recorder:
    """Append-only columns of per-step values."""

    def __init__(self) -> None:
        self._cols: dict[str, list[Any]] = defaultdict(list)

    def __len__(self) -> int:
        return len(self._cols.get("t", ()))

    def add(self, **values: Any) -> None:
        """Append one value to each named column (arrays are copied)."""
        for key, val in values.items():
            self._cols[key].append(np.array(val, copy=True) if not isinstance(val, str) else val)

    def add_step(self, rec: StepRecord, ref_center: np.ndarray) -> None:
        """Append what the swarm layer computed in one control step."""
        out = rec.evaluation.outputs
        self.add(
            t=rec.t,
            temperature=out.temperature,
            potential=out.potential,
            center=out.center,
            center_ref=ref_center,
            center_error=float(np.linalg.norm(rec.control.center_error)),
            u=rec.u,
            max_abs_u=float(np.max(np.abs(rec.u))),
            nu=rec.control.nu,
            sliding=rec.control.sliding,
            in_layer=rec.control.in_layer,
            feasible=rec.allocation.feasible,
            status=rec.allocation.status,
            residual=rec.allocation.residual,
            bound=math.nan if rec.bound is None else rec.bound,
        )

    def arrays(self) -> dict[str, np.ndarray]:
        """Columns stacked into arrays (first axis: step)."""
        return {k: np.array(v) for k, v in self._cols.items()}

    def save(self, path: str | Path) -> None:
        """Write the columns to a compressed ``.npz`` file."""
        np.savez_compressed(path, **self.arrays())


def swarm_metrics(
    series: dict[str, np.ndarray],
    *,
    temperature_target: float,
    potential_target: float,
    steady_fraction: float = 0.25,
) -> dict[str, Any]:
    """Regulation metrics: final values and max errors over the last ``steady_fraction``.

    Parameters
    ----------
    series : dict of arrays from :meth:`Recorder.arrays`
    temperature_target, potential_target : float
        T_des and J_des (constant targets).
    steady_fraction : float
        Share of the run, at its end, taken as steady state (0.25: last quarter).
    """
    if len(series.get("t", ())) == 0:
        return {"steps": 0}  # nothing was recorded (the run failed before its first step)
    n = len(series["t"])
    if n == 0:
        return {"steps": 0}
    start = min(n - 1, int(math.floor(n * (1 - steady_fraction))))
    temp, pot = series["temperature"], series["potential"]
    layer = series["in_layer"]
    first_all_in = np.flatnonzero(np.all(layer, axis=1))
    return {
        "temperature_target": float(temperature_target),
        "potential_target": float(potential_target),
        "temperature_final": float(temp[-1]),
        "potential_final": float(pot[-1]),
        "temperature_steady_error": float(np.max(np.abs(temp[start:] - temperature_target))),
        "potential_steady_error": float(np.max(np.abs(pot[start:] - potential_target))),
        "center_error_final": float(series["center_error"][-1]),
        "max_abs_u": float(np.max(series["max_abs_u"])),
        "max_abs_u_steady_quarter": float(np.max(series["max_abs_u"][start:])),
        "sliding_in_layer_steady": bool(np.all(layer[start:])),
        "sliding_first_all_in_layer_s": (
            float(series["t"][first_all_in[0]]) if first_all_in.size else None
        ),
        "allocation_infeasible_steps": int(np.sum(~series["feasible"])),
        "steps": int(n),
    }


def write_json(path: str | Path, data: dict[str, Any]) -> None:
    """Write ``data`` as indented JSON (NaN written as null)."""

    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if isinstance(v, np.generic):
            return clean(v.item())
        return v

    Path(path).write_text(json.dumps(clean(data), indent=2) + "\n")


@dataclass
class RunResult:
    """A finished (or failed) run: metrics, time series and where files went."""

    metrics: dict[str, Any]
    series: dict[str, np.ndarray]
    files: dict[str, str] = field(default_factory=dict)
    error: str | None = None
