"""The cost curve: time per control tick against the member count, split by part.

Robots (M = 6, 20, 50, 100): the two-loop scheme of ``wmr-circle --members M`` (the task
posed per member), every part timed inside the same run by wrapping its entry point:
the swarm model (evaluation and RK4 stages), the sliding laws, the safe allocation (its
rows included), the tracker (DFL law and wheel commands), the engine's state reads and
motor writes, and the physics (``stepSimulation``); beside them bare physics of the
same robots for the same number of physics steps, and the allocation without safety
(the bounded QP and the pseudo-inverse replayed on the run's own ``(B, nu, bound)``).

Point masses (M = 6 ... 1000): the same split for the swarm model with the safe
allocation (no engine, no tracker), in two windows: the start's transient (as for the
robots) and steady flight (from 5 s, :data:`STEADY_FROM` ticks in), where the bound has
switched and the rows' dual settles every tick.

Each part's exponent is the slope of a least-squares line through ``log t`` against
``log M``. ``python -m benchmarks scale [--quick] [--plot docs/scale.png]``.
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable

import numpy as np

__all__ = ["bench_scale", "format_scale", "plot_scale"]

ROBOTS = (6, 20, 50, 100)
POINT_MASS = (6, 20, 50, 100, 300, 1000)
#: First tick of the point masses' steady window (5 s at 60 Hz).
STEADY_FROM = 300


class _Timers:
    """Accumulated seconds per part, filled by wrapped callables."""

    def __init__(self) -> None:
        self.total: dict[str, float] = defaultdict(float)

    def wrap(self, part: str, fn: Callable) -> Callable:
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.total[part] += time.perf_counter() - t0

        return timed


def _instrument(sim, timers: _Timers, record: list) -> None:
    """Wrap the parts of a :class:`SwarmSimulation` (instance attributes only)."""
    model = sim.model
    model.evaluate = timers.wrap("model", model.evaluate)
    model.acceleration = timers.wrap("model", model.acceleration)
    sim.controller.compute = timers.wrap("sliding", sim.controller.compute)
    solve = sim._qp.solve  # timed inside _safe_allocation, with the rows' construction

    def solve_and_record(B, nu, lo, hi, **rows):
        record.append((np.array(B), np.array(nu), float(np.max(hi))))
        return solve(B, nu, lo, hi, **rows)

    sim._qp.solve = solve_and_record
    sim._safe_allocation = timers.wrap("allocation", sim._safe_allocation)


def _replay(record: list, num_members: int, dim: int = 2) -> dict[str, float]:
    """Seconds per tick of the plain bounded QP and of the pinv on the run's problems."""
    from swarm_env.allocation import QPAllocator, allocate

    k = num_members * dim
    warm = QPAllocator(dim + 2, k)  # a pass untimed: the box-only kernel's first call
    for B, nu, bound in record:  # loads or compiles it (numba, ~0.3 s)
        warm.solve(B, nu, -bound, bound)
    qp = QPAllocator(dim + 2, k)
    t0 = time.perf_counter()
    for B, nu, bound in record:
        qp.solve(B, nu, -bound, bound)
    t_qp = time.perf_counter() - t0
    t0 = time.perf_counter()
    for B, nu, _ in record:
        allocate(B, nu, method="pinv")
    t_pinv = time.perf_counter() - t0
    n = max(1, len(record))
    return {"qp_plain": t_qp / n, "pinv": t_pinv / n}


def _robots(num_members: int, warmup: int, ticks: int) -> dict[str, float]:
    from swarm_env.robots import two_loop as two_loop_module
    from swarm_env.robots.world import RobotWorld
    from swarm_env.scenarios.wmr_circle import WmrConfig, build_two_loop

    config = WmrConfig(num_members=num_members)
    x0, v0 = config.initial_state(np.random.default_rng(0))
    loop = build_two_loop(config)
    timers, record = _Timers(), []
    try:
        loop.reset(x0, v0)
        for _ in range(warmup):
            loop.tick()
        _instrument(loop.sim, timers, record)
        world, tracker = loop.world, loop.tracker
        world.step = timers.wrap("physics", world.step)
        world.measure = timers.wrap("engine_io", world.measure)
        world.drive = timers.wrap("engine_io", world.drive)
        tracker.step = timers.wrap("tracker", tracker.step)
        wheel = two_loop_module.wheel_command
        two_loop_module.wheel_command = timers.wrap("tracker", wheel)
        try:
            t0 = time.perf_counter()
            for _ in range(ticks):
                loop.tick()
            total = time.perf_counter() - t0
        finally:
            two_loop_module.wheel_command = wheel
        steps = ticks * config.loop.substeps
        state = loop.robot_state
        with RobotWorld(num_members, physics_hz=config.loop.physics_hz) as bare:
            bare.reset(state.position, state.heading, speeds=np.full(num_members, 1.0))
            speed = np.full(num_members, 30.0)
            bare.set_wheel_speeds(speed, 0.9 * speed)
            t0 = time.perf_counter()
            bare.step(steps)
            t_bare = time.perf_counter() - t0
    finally:
        loop.world.close()
    row = {part: t / ticks for part, t in timers.total.items()}
    row["total"] = total / ticks
    row["bare_physics"] = t_bare / ticks
    row.update(_replay(record, num_members))
    return row


def _point_mass(num_members: int, warmup: int, ticks: int) -> dict[str, float]:
    from swarm_env.scenarios.wmr_circle import WmrConfig, build_simulation

    config = WmrConfig(num_members=num_members)
    sim = build_simulation(config)
    sim.reset(*config.initial_state(np.random.default_rng(0)))
    for _ in range(warmup):
        sim.step()
    timers, record = _Timers(), []
    _instrument(sim, timers, record)
    t0 = time.perf_counter()
    for _ in range(ticks):
        sim.step()
    total = time.perf_counter() - t0
    row = {part: t / ticks for part, t in timers.total.items()}
    row["total"] = total / ticks
    row.update(_replay(record, num_members))
    return row


def _load_kernels() -> None:
    """One untimed pass through every compiled path: numba compiles a kernel at its first
    call (seconds) and caches it on disk, so in a fresh checkout the first size to reach a
    kernel would time the compiler (350 ms a tick at 50 robots, where the rows' dual is
    first called). 100 point masses over their first 2 s reach the pair and rate
    kernels, the neighbour test, the box-only and rows' duals and the relaxation; 50
    robots the robots' sparse rows."""
    _point_mass(100, 120, 1)
    _robots(50, 60, 1)


def bench_scale(*, quick: bool = False) -> dict[str, list[dict]]:
    """Rows ``{"members", part: seconds per control tick, ...}`` for the robots, the point
    masses in the start's transient and the point masses in steady flight.

    The transient window starts at tick 30 (``quick``: 30 ticks for the robots, 15 for
    the point masses) or 120 (120 ticks): the bound is still 25 N, the swarm expands into
    its target and most steps relax ``B u = nu``. The point masses' steady window starts
    at :data:`STEADY_FROM` (5 s) and is as long. The compiled kernels are loaded (or, in a
    fresh checkout, compiled and cached) by an untimed pass first (:func:`_load_kernels`).
    """
    _load_kernels()
    warmup, ticks = (30, 30) if quick else (120, 120)
    robots = [{"members": m, **_robots(m, warmup, ticks)} for m in ROBOTS]
    pm_ticks = ticks // 2 if quick else ticks
    point = [{"members": m, **_point_mass(m, warmup, pm_ticks)} for m in POINT_MASS]
    steady = [{"members": m, **_point_mass(m, STEADY_FROM, pm_ticks)} for m in POINT_MASS]
    return {"robots": robots, "point_mass": point, "point_mass_steady": steady}


def exponents(rows: list[dict]) -> dict[str, float]:
    """Slope of ``log t`` against ``log M`` for every part present in all rows."""
    parts = [k for k in rows[0] if k != "members" and all(r.get(k, 0) > 0 for r in rows)]
    m = np.log([r["members"] for r in rows])
    return {p: float(np.polyfit(m, np.log([r[p] for r in rows]), 1)[0]) for p in parts}


def format_scale(result: dict[str, list[dict]]) -> str:
    """Tables in ms per control tick with each part's fitted exponent, and the ratios."""
    out = []
    for name, rows in result.items():
        parts = [k for k in rows[0] if k != "members"]
        lines = [f"{name}: ms per control tick (1/60 s)", "  ".join(["M".rjust(5)] + [
            p.rjust(12) for p in parts])]  # fmt: skip
        for r in rows:
            cells = [f"{r[p] * 1e3:12.3f}" for p in parts]
            lines.append("  ".join([str(r["members"]).rjust(5)] + cells))
        exp = exponents(rows)
        lines.append("  ".join(["slope".rjust(5)] + [
            (f"{exp[p]:12.2f}" if p in exp else " " * 12) for p in parts]))  # fmt: skip
        for r in rows:
            ratio = [f"M={r['members']}: safe/plain QP {r['allocation'] / r['qp_plain']:.2f}x",
                     f"plain QP/pinv {r['qp_plain'] / r['pinv']:.2f}x"]  # fmt: skip
            if "bare_physics" in r:
                ratio.append(f"loop/bare physics {r['total'] / r['bare_physics']:.2f}x")
            else:
                ratio.append(f"real time {1 / 60 / r['total']:.2f}x")
            lines.append("  " + ", ".join(ratio))
        out.append("\n".join(lines))
    return "\n\n".join(out)


def plot_scale(result: dict[str, list[dict]], path) -> None:
    """Log-log plot of every part against M, one panel per plant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(result), figsize=(5.5 * len(result), 4.2))
    for ax, (name, rows) in zip(axes, result.items(), strict=True):
        m = [r["members"] for r in rows]
        exp = exponents(rows)
        for part in [k for k in rows[0] if k != "members"]:
            label = f"{part} (slope {exp[part]:.2f})" if part in exp else part
            style = "--" if part in ("bare_physics", "qp_plain", "pinv") else "-"
            ax.loglog(m, [r[part] * 1e3 for r in rows], style, marker="o", ms=3, label=label)
        ax.axhline(1e3 / 60, color="k", lw=0.6, ls=":")
        ax.set_title(f"{name.replace('_', ' ')}: time per control tick")
        ax.set_xlabel("members M")
        ax.set_ylabel("ms per tick (dotted: real time)")
        ax.legend(fontsize=7)
        ax.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
