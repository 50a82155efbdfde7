"""Micro-benchmark of the control allocation (:mod:`swarm_env.allocation`).

:func:`bench_allocation` times, in one run and on the same rollout-like sequence of
effectiveness matrices, the pinv law, the warm-started :class:`QPAllocator` with
inactive / active / infeasible bounds, a cold OSQP setup + solve, and the
:func:`min_feasible_bound` LP.  :func:`format_table` renders the rows.  Nothing is
printed here; the CLI does that.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Sequence

import numpy as np

from swarm_env.allocation import QPAllocator, allocate, min_feasible_bound

__all__ = ["bench_allocation", "format_table"]


def _effectiveness(
    x: np.ndarray,
    v: np.ndarray,
    g: np.ndarray,
    wbar: np.ndarray,
    wtil: np.ndarray,
    alpha: np.ndarray,
) -> np.ndarray:
    """Effectiveness matrix ``B`` of the swarm (stand-in for ``SwarmModel.effectiveness``).

    Parameters
    ----------
    x, v : numpy.ndarray, shape (M, n)
        Member positions and velocities.
    g : numpy.ndarray, shape (M,)
        ``h_i / m_i``.
    wbar, wtil, alpha : numpy.ndarray, shape (M,)
        Member weights.

    Returns
    -------
    numpy.ndarray, shape (n + 2, n * M)
        Rows: centre (n), temperature, potential; columns member-major.
    """
    M, n = x.shape
    Wbar, Wtil = wbar.sum(), wtil.sum()
    xbar = wbar @ x / Wbar
    vbar = wbar @ v / Wbar
    chi = alpha @ (x - xbar) / Wbar
    B = np.empty((n + 2, n * M))
    B[:n] = np.kron((wbar / Wbar * g)[None, :], np.eye(n))
    B[n] = ((g / M)[:, None] * (wtil[:, None] * v - (Wtil / Wbar) * wbar[:, None] * vbar)).ravel()
    B[n + 1] = (g[:, None] * (alpha[:, None] * (x - xbar) - wbar[:, None] * chi)).ravel()
    return B


def _rollout(
    M: int, steps: int, rng: np.random.Generator, n: int = 2
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """A slowly drifting sequence of ``(B, nu)`` pairs, as along a rollout."""
    g = rng.uniform(0.5, 2.0, M)
    wbar = rng.uniform(0.5, 2.0, M)
    wtil = rng.uniform(0.5, 2.0, M)
    alpha = rng.uniform(0.5, 2.0, M)
    x = rng.normal(size=(M, n))
    v = rng.normal(size=(M, n))
    nu0 = rng.normal(size=n + 2)
    dt = 0.01
    Bs, nus = [], []
    for _ in range(steps):
        Bs.append(_effectiveness(x, v, g, wbar, wtil, alpha))
        nus.append(nu0 + 0.01 * rng.normal(size=n + 2))
        x = x + dt * v
        v = v + dt * rng.normal(size=(M, n))
    return Bs, nus


def _time_calls(fn: Callable[[int], object], count: int) -> tuple[np.ndarray, list[object]]:
    times = np.empty(count)
    out = []
    for i in range(count):
        t0 = time.perf_counter()
        out.append(fn(i))
        times[i] = time.perf_counter() - t0
    return times * 1e6, out


def bench_allocation(
    sizes: Sequence[int] = (6, 20, 100),
    repeats: int = 200,
    *,
    seed: int = 0,
    lp_repeats: int | None = None,
    cold_repeats: int | None = None,
    safety: bool = True,
) -> list[dict[str, float | int | str]]:
    """Time the allocation laws on rollout-like effectiveness matrices (2-D swarm).

    For each swarm size ``M`` a sequence of ``repeats`` slowly drifting ``(B, nu)``
    pairs is generated and every method is timed per call on it:

    * ``pinv_us``: ``allocate(..., method="pinv")``.
    * ``qp_inactive_us``: warm :class:`QPAllocator`, bounds at twice the pinv peak
      (never active: the pinv fast path).
    * ``qp_active_us``: warm :class:`QPAllocator`, symmetric bound halfway between
      :func:`min_feasible_bound` and the pinv peak (active, feasible: OSQP runs).
    * ``qp_infeasible_us``: warm :class:`QPAllocator`, bound at half the minimum
      feasible bound (infeasibility proof + weighted least-squares fallback).
    * ``qp_cold_us``: a new :class:`QPAllocator` per call (OSQP setup + solve),
      active bounds.
    * ``lp_us``: :func:`min_feasible_bound` (HiGHS).

    Times are medians over the calls, in microseconds; ``*_mean_us`` are means (they
    include the rare exact LP/active-set refinements).

    Parameters
    ----------
    sizes : sequence of int
        Numbers of members ``M``.
    repeats : int
        Calls per method and size.
    seed : int
        Seed of ``numpy.random.default_rng``.
    lp_repeats, cold_repeats : int, optional
        Calls for the slower LP / cold measurements (default ``min(repeats, 50)``).
    safety : bool
        Also time the safe allocation (:func:`bench_safety`, keys ``safety_*``).

    Returns
    -------
    list of dict
        One row per size with keys ``M``, ``k``, the ``*_us`` timings above,
        ``ratio_active`` / ``ratio_inactive`` (warm QP over pinv, medians),
        ``active_status`` (counts of ``status/method`` for the active case) and
        ``max_residual`` (largest ``max|B u - nu|`` over the feasible active calls).
    """
    if repeats < 2:
        raise ValueError(f"repeats must be >= 2; got {repeats!r}")
    rng = np.random.default_rng(seed)
    n_slow = min(repeats, 50) if lp_repeats is None else lp_repeats
    n_cold = min(repeats, 50) if cold_repeats is None else cold_repeats
    rows = [_bench_size(int(M), repeats, n_slow, n_cold, rng) for M in sizes]
    if safety:
        for row, extra in zip(rows, bench_safety(sizes, min(repeats, 120)), strict=True):
            row.update({f"safety_{key}": val for key, val in extra.items() if key != "M"})
    return rows


def _bench_size(
    M: int, repeats: int, n_slow: int, n_cold: int, rng: np.random.Generator
) -> dict[str, float | int | str]:
    Bs, nus = _rollout(M, repeats + 1, rng)
    m, k = Bs[0].shape
    peak = float(np.max(np.abs(allocate(Bs[0], nus[0], method="pinv").u)))
    t0 = min_feasible_bound(Bs[0], nus[0])
    b_active = t0 + 0.5 * (peak - t0)
    b_inactive = 2.0 * peak
    b_infeasible = 0.5 * t0

    # Warm-up (imports, first OSQP setups) outside the timed calls.
    for b in (b_active, b_infeasible):
        QPAllocator(m, k).solve(Bs[0], nus[0], -b, b)

    pinv_t, _ = _time_calls(lambda i: allocate(Bs[i], nus[i], method="pinv"), repeats)

    def warm(b: float) -> tuple[np.ndarray, list[object]]:
        alloc = QPAllocator(m, k)
        alloc.solve(Bs[-1], nus[-1], -b, b)  # set up first: time warm calls only
        return _time_calls(lambda i: alloc.solve(Bs[i], nus[i], -b, b), repeats)

    inactive_t, _ = warm(b_inactive)
    active_t, active_res = warm(b_active)
    infeasible_t, _ = warm(b_infeasible)
    cold_t, _ = _time_calls(
        lambda i: QPAllocator(m, k).solve(Bs[i], nus[i], -b_active, b_active), n_cold
    )
    lp_t, _ = _time_calls(lambda i: min_feasible_bound(Bs[i], nus[i]), n_slow)

    counts = Counter(f"{r.status}/{r.method}" for r in active_res)
    feas = [r.residual for r in active_res if r.feasible]
    pinv_med = float(np.median(pinv_t))
    return {
        "M": M,
        "k": int(k),
        "pinv_us": pinv_med,
        "qp_inactive_us": float(np.median(inactive_t)),
        "qp_active_us": float(np.median(active_t)),
        "qp_active_mean_us": float(np.mean(active_t)),
        "qp_infeasible_us": float(np.median(infeasible_t)),
        "qp_infeasible_mean_us": float(np.mean(infeasible_t)),
        "qp_cold_us": float(np.median(cold_t)),
        "lp_us": float(np.median(lp_t)),
        "ratio_active": float(np.median(active_t)) / pinv_med,
        "ratio_inactive": float(np.median(inactive_t)) / pinv_med,
        "active_status": ", ".join(f"{key}:{c}" for key, c in sorted(counts.items())),
        "max_residual": float(max(feas)) if feas else float("nan"),
    }


_COLUMNS = (
    ("M", "M", "{:d}"),
    ("k", "k", "{:d}"),
    ("pinv_us", "pinv", "{:.1f}"),
    ("qp_inactive_us", "qp inact", "{:.1f}"),
    ("qp_active_us", "qp act", "{:.1f}"),
    ("qp_active_mean_us", "act mean", "{:.1f}"),
    ("qp_infeasible_us", "qp infeas", "{:.1f}"),
    ("qp_cold_us", "qp cold", "{:.1f}"),
    ("lp_us", "LP", "{:.1f}"),
    ("ratio_active", "act/pinv", "{:.2f}"),
    ("ratio_inactive", "inact/pinv", "{:.2f}"),
)


def format_table(rows: Sequence[dict[str, float | int | str]]) -> str:
    """Render :func:`bench_allocation` rows as a fixed-width text table (times in us).

    Parameters
    ----------
    rows : sequence of dict
        Output of :func:`bench_allocation`.

    Returns
    -------
    str
        Header, one line per row, then the status counts of the active case.
    """
    header = [title for _, title, _ in _COLUMNS]
    body = [[fmt.format(row[key]) for key, _, fmt in _COLUMNS] for row in rows]
    widths = [max(len(c) for c in col) for col in zip(header, *body, strict=True)]
    lines = [
        "  ".join(c.rjust(w) for c, w in zip(line, widths, strict=True)) for line in [header, *body]
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    for row in rows:
        lines.append(
            f"M={row['M']}: active-bound statuses {row['active_status']}; "
            f"max residual {row['max_residual']:.1e}"
        )
    for row in rows:
        if "safety_safe_us" in row:
            lines.append(
                f"M={row['M']} safe allocation (pairwise barrier rows, point-mass rollout): "
                f"{row['safety_rows']:.0f} rows, rows + QP {row['safety_tick_us']:.1f} us a tick;"
                f" QP {row['safety_safe_us']:.1f} us (mean {row['safety_safe_mean_us']:.1f}) "
                f"vs {row['safety_plain_us']:.1f} us without rows "
                f"({row['safety_safe/plain']:.2f}x); {row['safety_statuses']}"
            )
    return "\n".join(lines)


#: Ticks of the safe-allocation rollout before its problems are recorded (2 s).
WARMUP = 120


def _safety_rollout(M: int, steps: int, warmup: int = WARMUP):
    """Allocation problems of the ``wmr-circle`` task at ``M`` members on the swarm model,
    posed per member, with the default safe allocation (barriers, grip and speed rows).

    The rollout runs ``warmup`` ticks first (2 s: past the first tick's set-up, in the
    bound's transient), then records the ``(B, nu, lo, hi, G, h, named)`` that the safe
    allocation solved at each of ``steps`` ticks (rows as it built them, sparse from 64
    members; ``named``: the row ids and priorities).
    """
    from swarm_env.scenarios.wmr_circle import WmrConfig, build_simulation

    sim = build_simulation(WmrConfig(num_members=M))
    sim.reset(*WmrConfig(num_members=M).initial_state(np.random.default_rng(0)))
    for _ in range(warmup):
        sim.step()
    problems, build = [], []
    solve = sim._qp.solve
    rows_fn = sim._safe_allocation

    def record(B, nu, lo, hi, G=None, h=None, **named):
        problems.append((np.array(B), np.array(nu), lo.copy(), hi.copy(), G, h, named))
        return solve(B, nu, lo, hi, G=G, h=h, **named)

    def timed(*args):
        t0 = time.perf_counter()
        out = rows_fn(*args)
        build.append(time.perf_counter() - t0)
        return out

    sim._qp.solve = record
    sim._safe_allocation = timed
    for _ in range(steps):
        sim.step()
    return problems, build


def bench_safety(
    sizes: Sequence[int] = (6, 20, 100), steps: int = 120
) -> list[dict[str, float | int | str]]:
    """The safe allocation (barrier rows) against the plain QP on the same problems.

    For each ``M``, the problems of a point-mass rollout (:func:`_safety_rollout`) are
    solved by a warm :class:`QPAllocator` with the rows (``safe_us``) and without them
    (``plain_us``); ``tick_us`` is the rollout's own cost of a tick's safe allocation
    (building the rows and solving), ``rows`` their median number per step. Medians in
    microseconds.
    """
    return [_bench_safety_size(int(M), steps) for M in sizes]


def _bench_safety_size(M: int, steps: int) -> dict[str, float | int | str]:
    problems, ticks = _safety_rollout(M, steps)
    m, k = problems[0][0].shape
    # as the simulation builds it: rows on one member's two forces eliminated per member
    safe, plain = QPAllocator(m, k, block=2), QPAllocator(m, k)
    safe_t, safe_res = _time_calls(
        lambda i: safe.solve(
            *problems[i][:4], G=problems[i][4], h=problems[i][5], **problems[i][6]
        ),
        steps,
    )
    plain_t, _ = _time_calls(lambda i: plain.solve(*problems[i][:4]), steps)
    counts = Counter(f"{r.status}/{r.method}" for r in safe_res)
    rows = [0 if p[4] is None else p[4].shape[0] for p in problems]
    return {
        "M": M,
        "rows": float(np.median(rows)),
        "tick_us": float(np.median(ticks) * 1e6),
        "plain_us": float(np.median(plain_t)),
        "safe_us": float(np.median(safe_t)),
        "safe_mean_us": float(np.mean(safe_t)),
        "safe/plain": float(np.median(safe_t) / np.median(plain_t)),
        "statuses": ", ".join(f"{key}:{c}" for key, c in sorted(counts.items())),
    }
