"""Pairs of members within a distance, by a k-d tree instead of all ``M (M - 1) / 2`` pairs.

Barrier rows, the safe-set check of a start and the closest-pair metric only concern
members near each other. :func:`close_pairs` finds them with SciPy's ``cKDTree`` in
``O(M log M)`` plus the number of pairs returned; below :data:`ALL_PAIRS_BELOW` members
the dense enumeration is cheaper and gives the same pairs in the same order.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["ALL_PAIRS_BELOW", "all_pairs", "close_pairs", "closest_distance"]

#: Member count from which the k-d tree is used (dense enumeration below it).
ALL_PAIRS_BELOW = 40


@functools.lru_cache(maxsize=16)
def _triu(m: int) -> tuple[np.ndarray, np.ndarray]:
    i, j = np.triu_indices(m, 1)
    i.flags.writeable = False
    j.flags.writeable = False
    return i, j


def all_pairs(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Every pair ``i < j`` of ``m`` members, row-major (read-only arrays)."""
    return _triu(m)


def close_pairs(x: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays ``(i, j)``, ``i < j``, of the pairs closer than ``radius`` (or equal).

    Parameters
    ----------
    x : (M, n) array, m
    radius : float, m
        ``inf`` returns every pair.

    Returns
    -------
    i, j : (p,) int arrays, sorted by ``(i, j)`` (the order of :func:`all_pairs`).
    """
    m = x.shape[0]
    if m < ALL_PAIRS_BELOW or not np.isfinite(radius):
        i, j = all_pairs(m)
        if not np.isfinite(radius):
            return i, j
        d = x[i] - x[j]
        keep = np.einsum("pk,pk->p", d, d) <= radius * radius
        return i[keep], j[keep]
    found = cKDTree(x).query_pairs(radius, output_type="ndarray")
    if found.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty.copy()
    order = np.lexsort((found[:, 1], found[:, 0]))
    found = found[order]
    return found[:, 0].astype(np.int64), found[:, 1].astype(np.int64)


def closest_distance(x: np.ndarray) -> float:
    """The smallest distance between two members (m); ``inf`` for fewer than two."""
    m = x.shape[0]
    if m < 2:
        return float("inf")
    if m < ALL_PAIRS_BELOW:
        i, j = all_pairs(m)
        d = x[i] - x[j]
        return float(np.sqrt(np.einsum("pk,pk->p", d, d).min()))
    dist, _ = cKDTree(x).query(x, k=2)
    return float(dist[:, 1].min())
