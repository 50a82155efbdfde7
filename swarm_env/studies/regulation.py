"""``energetic-swarm run regulation``: the paper's Fig. 2 run, with its files."""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path

from tqdm.auto import tqdm

from swarm_env.errors import SimulationError
from swarm_env.output.recording import Recorder, RunResult, swarm_metrics, write_json
from swarm_env.scenarios.regulation import RegulationConfig, build_regulation

__all__ = ["run_regulation"]


def run_regulation(
    config: RegulationConfig, out: str | Path | None = None, *, progress: bool = False
) -> RunResult:
    """Run the regulation scenario; write ``metrics.json``, ``series.npz`` and the plot.

    A failure part-way keeps what finished: metrics of the steps done are written
    with ``"error"`` set, and the exception is re-raised.
    """
    from swarm_env.output.plots import plot_regulation  # matplotlib only when files are written

    sim, ref = build_regulation(config)
    steps = int(round(config.duration / config.dt))
    rec = Recorder()
    error = None
    wall0 = time.perf_counter()
    try:
        for _ in tqdm(range(steps), desc="regulation", disable=not progress, leave=False):
            step = sim.step()
            rec.add_step(step, ref.center(step.t)[0])
    except Exception as exc:  # keep what finished, then report
        error = f"{type(exc).__name__}: {exc}"
    wall = time.perf_counter() - wall0
    series = rec.arrays()
    metrics = swarm_metrics(
        series,
        temperature_target=config.temperature_target,
        potential_target=config.potential_target,
    )
    metrics.update(
        scenario="regulation",
        sim_time_s=float(len(rec) * config.dt),
        wall_time_s=wall,
        seed=config.seed,
        error=error,
        config={k: v for k, v in asdict(config).items() if k not in ("params", "gains")},
        params=config.params.to_dict(),
        gains=asdict(config.gains),
    )
    result = RunResult(metrics, series, error=error)
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "metrics.json", metrics)
        rec.save(out / "series.npz")
        result.files = {"metrics": str(out / "metrics.json"), "series": str(out / "series.npz")}
        if len(rec):
            result.files["plot"] = str(plot_regulation(series, metrics, out / "regulation.png"))
    if error is not None:
        raise SimulationError(f"regulation run failed after {len(rec)} steps: {error}")
    return result
