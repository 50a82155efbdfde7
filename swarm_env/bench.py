"""Speed benchmarks: every figure is a ratio or a time measured in the same run.

``energetic-swarm bench [allocation|model|robots|env|all]`` prints tables; none of
this is asserted in the tests (machines are noisy).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

__all__ = ["time_call", "bench_model", "run_benchmarks", "format_rows"]


def time_call(fn: Callable[[], object], *, min_time: float = 0.2, repeats: int = 5) -> float:
    """Best-of-``repeats`` mean seconds per call of ``fn``, each batch at least ``min_time``."""
    fn()
    n = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        dt = time.perf_counter() - t0
        if dt >= min_time / 4 or n >= 1 << 20:
            break
        n *= 4
    best = dt / n
    for _ in range(repeats - 1):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def format_rows(rows: list[dict], title: str) -> str:
    """A fixed-width table of dict rows (same keys)."""
    if not rows:
        return f"{title}\n(no rows)"
    keys = list(rows[0])

    def fmt(v):
        return f"{v:.3g}" if isinstance(v, float) else str(v)

    width = {k: max(len(k), *(len(fmt(r[k])) for r in rows)) for k in keys}
    lines = [title, "  ".join(k.rjust(width[k]) for k in keys)]
    lines += ["  ".join(fmt(r[k]).rjust(width[k]) for k in keys) for r in rows]
    return "\n".join(lines)


def bench_model(sizes=(6, 20, 100, 1000), *, quick: bool = False) -> list[dict]:
    """Cost of one model evaluation (interaction + outputs + drift + B) and one RK4 step."""
    from .params import SwarmParams
    from .swarm import SwarmModel

    rows = []
    rng = np.random.default_rng(0)
    for m in sizes:
        model = SwarmModel(SwarmParams(num_members=m))
        x = rng.uniform(-np.sqrt(m), np.sqrt(m), (m, 2))
        v = rng.normal(size=(m, 2))
        kw = {"min_time": 0.05 if quick else 0.2, "repeats": 3 if quick else 5}
        t_int = time_call(lambda model=model, x=x: model.interaction(x), **kw)
        t_eval = time_call(lambda model=model, x=x, v=v: model.evaluate(x, v), **kw)
        rows.append(
            {
                "members": m,
                "interaction_us": t_int * 1e6,
                "evaluate_us": t_eval * 1e6,
                "us_per_member": t_eval * 1e6 / m,
            }
        )
    return rows


def run_benchmarks(what: str = "all", *, quick: bool = False) -> str:
    """Run the named benchmark group(s) and return the printed report."""
    out = []
    if what in ("all", "model"):
        title = "swarm model: evaluate = u_in + outputs + drift + B"
        out.append(format_rows(bench_model(quick=quick), title))
    if what in ("all", "allocation"):
        from .bench_allocation import bench_allocation
        from .bench_allocation import format_table as fmt_alloc

        out.append(fmt_alloc(bench_allocation()))
    if what in ("all", "robots"):
        from .bench_robots import bench_robots

        out.append(bench_robots(quick=quick))
    if what in ("all", "env"):
        from .bench_env import bench_envs

        out.append(bench_envs(quick=quick))
    return "\n\n".join(out)
