"""Timing and table helpers shared by the benchmarks."""

from __future__ import annotations

import time
from collections.abc import Callable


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
