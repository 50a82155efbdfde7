"""Speed benchmarks: every figure is a ratio or a time measured in the same run.

``energetic-swarm bench [allocation|model|robots|env|envelope|scale|all]`` and ``python -m
benchmarks [...]`` print tables; none of this is asserted in the tests (machines are
noisy). ``envelope`` sweeps a small envelope grid with 1 and with 2 workers (minutes);
``scale`` splits a control tick into its parts from 6 to 1,000 members.
"""

from __future__ import annotations

import numpy as np

from benchmarks.common import format_rows, time_call

WHAT = ("all", "allocation", "model", "robots", "env", "envelope", "scale")

__all__ = ["WHAT", "bench_model", "run_benchmarks"]


def bench_model(sizes=(6, 20, 100, 300, 1000), *, quick: bool = False) -> list[dict]:
    """Cost of one model evaluation (interaction + outputs + drift + B), of the interaction
    alone and of its time derivative (the held barriers' jerk), with, from
    :data:`~swarm_env.core.kernels.KERNEL_FROM` members, the interaction by the numpy law
    and by the scalar kernel (each pair once) timed in the same run, as ratios to the
    plane's vectorised kernel."""
    from swarm_env.core import kernels
    from swarm_env.core.model import SwarmModel
    from swarm_env.core.params import SwarmParams

    rows = []
    rng = np.random.default_rng(0)
    for m in sizes:
        params = SwarmParams(num_members=m)
        model = SwarmModel(params)
        x = rng.uniform(-np.sqrt(m), np.sqrt(m), (m, 2))
        v = rng.normal(size=(m, 2))
        kw = {"min_time": 0.05 if quick else 0.2, "repeats": 3 if quick else 5}
        t_int = time_call(lambda model=model, x=x: model.interaction(x), **kw)
        t_eval = time_call(lambda model=model, x=x, v=v: model.evaluate(x, v), **kw)
        t_rate = time_call(lambda model=model, x=x, v=v: model.interaction_rate(x, v), **kw)
        row = {
            "members": m,
            "interaction_us": t_int * 1e6,
            "rate_us": t_rate * 1e6,
            "evaluate_us": t_eval * 1e6,
            "us_per_member": t_eval * 1e6 / m,
            "numpy/kernel": "-",  # the numpy law below KERNEL_FROM
            "scalar/kernel": "-",
        }
        if m >= kernels.KERNEL_FROM and kernels.available():
            saved = kernels.KERNEL_FROM
            kernels.KERNEL_FROM = 10**9  # the numpy law
            try:
                t_np = time_call(lambda model=model, x=x: model.interaction(x), **kw)
            finally:
                kernels.KERNEL_FROM = saved
            A, B = params.repulsion, params.attraction
            t_sc = time_call(lambda x=x, A=A, B=B: kernels._compiled(x, A, B), **kw)
            row["numpy/kernel"] = t_np / t_int
            row["scalar/kernel"] = t_sc / t_int
        rows.append(row)
    return rows


def run_benchmarks(what: str = "all", *, quick: bool = False, plot: str | None = None) -> str:
    """Run the named benchmark group(s) and return the printed report."""
    out = []
    if what in ("all", "model"):
        title = "swarm model: evaluate = u_in + outputs + drift + B"
        out.append(format_rows(bench_model(quick=quick), title))
    if what in ("all", "allocation"):
        from benchmarks.allocation import bench_allocation
        from benchmarks.allocation import format_table as fmt_alloc

        out.append(fmt_alloc(bench_allocation()))
    if what in ("all", "robots"):
        from benchmarks.robots import bench_robots

        out.append(bench_robots(quick=quick))
    if what in ("all", "env"):
        from benchmarks.envs import bench_envs

        out.append(bench_envs(quick=quick))
    if what in ("all", "scale"):
        from benchmarks.scale import bench_scale, format_scale, plot_scale

        result = bench_scale(quick=quick)
        if plot is not None:
            plot_scale(result, plot)
        out.append(format_scale(result))
    if what in ("all", "envelope"):
        from benchmarks.envelope import bench_envelope, format_bench

        out.append(format_bench(bench_envelope(quick=quick)))
    return "\n\n".join(out)
