"""The paper's runs as data, and the runner that logs their metrics.

``regulation`` is the first simulation (Fig. 2): 20 members in 2-D, the center
held at the origin, T and J regulated to 1.00 and 200.00 with the unconstrained
pseudo-inverse allocation (32). ``wmr-circle`` (the six-robot run) lives in
:mod:`swarm_env.wmr`.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from swarm_env.core.model import SwarmModel
from swarm_env.core.params import ControllerGains, SwarmParams
from swarm_env.core.references import Reference
from swarm_env.core.simulation import SwarmSimulation, initial_state
from swarm_env.output.recording import Recorder, swarm_metrics, write_json

__all__ = ["RegulationConfig", "RunResult", "run_regulation"]


@dataclass(frozen=True)
class RegulationConfig:
    """The regulation run (Fig. 2).

    Parameters
    ----------
    num_members : int
        M (paper: 20).
    duration : float
        Simulated seconds.
    dt : float
        Control and integration period, s.
    temperature_target, potential_target : float
        T_des, J_des (paper: 1.00 and 200.00).
    seed : int
        Seeds the initial state (positions in a 3 m ball, velocities N(0, 1)).
    params : SwarmParams
        Swarm parameters; ``num_members`` is taken from this config.
    gains : ControllerGains
    """

    num_members: int = 20
    duration: float = 20.0
    dt: float = 0.01
    temperature_target: float = 1.0
    potential_target: float = 200.0
    seed: int = 0
    params: SwarmParams = field(default_factory=lambda: SwarmParams(num_members=20))
    gains: ControllerGains = field(default_factory=ControllerGains)

    def __post_init__(self) -> None:
        if not self.duration > 0:
            raise ValueError(f"duration must be > 0 seconds, got {self.duration}")
        if self.params.num_members != self.num_members:
            object.__setattr__(self, "params", self.params.with_members(self.num_members))


@dataclass
class RunResult:
    """A finished (or failed) run: metrics, time series and where files went."""

    metrics: dict[str, Any]
    series: dict[str, np.ndarray]
    files: dict[str, str] = field(default_factory=dict)
    error: str | None = None


def run_regulation(
    config: RegulationConfig, out: str | Path | None = None, *, progress: bool = False
) -> RunResult:
    """Run the regulation scenario; write ``metrics.json``, ``series.npz`` and the plot.

    A failure part-way keeps what finished: metrics of the steps done are written
    with ``"error"`` set, and the exception is re-raised.
    """
    from swarm_env.output.plots import plot_regulation  # matplotlib only when files are written

    rng = np.random.default_rng(config.seed)
    model = SwarmModel(config.params)
    ref = Reference.regulation(config.temperature_target, config.potential_target, model.dim)
    from swarm_env.core.sliding import SlidingController

    sim = SwarmSimulation(
        model, ref, controller=SlidingController(config.gains), dt=config.dt, allocation="pinv"
    )
    x0, v0 = initial_state(model.num_members, model.dim, rng)
    sim.reset(x0, v0)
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
        raise RuntimeError(f"regulation run failed after {len(rec)} steps: {error}")
    return result
