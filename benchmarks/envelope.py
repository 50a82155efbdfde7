"""Benchmark of the envelope sweep: 1 vs 2 workers in one run, and where the time goes.

The same grid is swept fresh with each worker count (no resume). Per-point CPU time
is split into the unbounded transient runs, the bounded-QP trials (and the QP
allocator's share of them) and the HiGHS LPs of the exact measurement; the pool
efficiency (summed per-point time over workers x wall) separates the pool's own
overhead and load balance from other work sharing the cores, which the 1-minute
load average before and after each run reports.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["bench_envelope", "format_bench"]


def bench_envelope(
    config: Any = None,
    *,
    workers: tuple[int, ...] = (1, 2),
    out: str | Path | None = None,
    progress: bool = False,
    quick: bool = False,
) -> dict[str, Any]:
    """Wall time of the same sweep with each worker count, and the phases' shares.

    Parameters
    ----------
    config : EnvelopeConfig, optional
        Default: a 4 x 4 grid with 2 initial conditions per point (``quick``: 3 x 3
        with 1).
    workers : tuple of int
        Worker counts, run in this order; the speed-up is against the first.
    out : path, optional
        Folder for the sweeps (default a temporary one).

    Returns
    -------
    dict
        ``rows`` (per worker count: ``wall_s``, ``speedup``, ``pool_efficiency``,
        ``process_s`` and ``cores_obtained`` (CPU the workers got, and per wall
        second), load averages, and ``speedup_own_cores``, the speed-up had each
        worker had a core: the CPU time per run over workers x pool efficiency),
        per-phase seconds and LP/QP counts of the last run.
    """
    from swarm_env.studies.envelope import EnvelopeConfig, run_envelope

    if config is None:
        config = (
            EnvelopeConfig(grid=3, initial_conditions=1)
            if quick
            else EnvelopeConfig(grid=4, initial_conditions=2)
        )
    base = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="envelope-bench-"))
    rows, last = [], None
    for w in workers:
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        last = run_envelope(
            config, base / f"w{w}", workers=w, progress=progress, fresh=True, plot=False
        )
        wall = time.perf_counter() - t0
        rows.append(
            {
                "workers": w,
                "wall_s": wall,
                "pool_efficiency": last["timing"]["cpu_s"] / (w * wall),
                # CPU the workers got: below w x wall when other jobs share the cores
                "process_s": last["timing"]["process_s"],
                "cores_obtained": last["timing"]["process_s"] / wall,
                "load_before": load,
                "load_after": os.getloadavg()[0],
            }
        )
    for r in rows:
        r["speedup"] = rows[0]["wall_s"] / r["wall_s"]
        # the same ratio had every worker had a core of its own (CPU-bound work)
        r["speedup_own_cores"] = (rows[0]["process_s"] / rows[0]["pool_efficiency"]) / (
            r["process_s"] / (r["workers"] * r["pool_efficiency"])
        )
    assert last is not None
    tm = last["timing"]
    return {
        "grid": config.grid,
        "initial_conditions": config.initial_conditions,
        "points": len(last["points"]),
        "rows": rows,
        "cores": os.cpu_count(),
        **{
            k: tm[k] for k in ("cpu_s", "process_s", "sim_s", "trial_s", "qp_s", "lp_s", "lp_calls")
        },
        "qp_steps": tm["qp_steps"],
        "lp_ms_per_call": 1e3 * tm["lp_s"] / max(tm["lp_calls"], 1),
        "qp_us_per_step": 1e6 * tm["qp_s"] / max(tm["qp_steps"], 1),
        "out": str(base),
    }


def format_bench(result: dict[str, Any]) -> str:
    """The benchmark as a small text table."""
    lines = [
        f"envelope sweep: {result['points']} points ({result['grid']}x{result['grid']}), "
        f"{result['initial_conditions']} initial conditions each; {result['cores']} cores",
        "workers   wall (s)   speed-up   pool efficiency   cores obtained   load avg before/after"
        "   speed-up with a core per worker",
    ]
    for r in result["rows"]:
        lines.append(
            f"{r['workers']:7d} {r['wall_s']:10.1f} {r['speedup']:10.2f}"
            f" {100 * r['pool_efficiency']:16.1f} % {r['cores_obtained']:8.2f}"
            f" ({r['process_s']:.1f} s CPU)"
            f"   {r['load_before']:.2f} / {r['load_after']:.2f}"
            f" {r['speedup_own_cores']:16.2f}"
        )
    cpu = result["cpu_s"]
    other = result["trial_s"] - result["qp_s"]
    lines += [
        f"per-point CPU time, summed: {cpu:.1f} s = unbounded runs {result['sim_s']:.1f} s "
        f"+ bounded trials {result['trial_s']:.1f} s + LP {result['lp_s']:.1f} s",
        f"QP allocator: {result['qp_s']:.1f} s ({100 * result['qp_s'] / cpu:.1f} %), "
        f"{result['qp_steps']} steps, {result['qp_us_per_step']:.0f} us/step; the trials' "
        f"model, sliding laws and RK4: {other:.1f} s",
        f"CPU time of the workers' processes: {result['process_s']:.1f} s (the per-point "
        "times above are wall times inside the workers)",
        f"LP (min_feasible_allocation): {result['lp_calls']} calls, "
        f"{result['lp_ms_per_call']:.2f} ms/call, {100 * result['lp_s'] / cpu:.1f} %",
    ]
    return "\n".join(lines)
