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

__all__ = ["ALL_PAIRS_BELOW", "all_pairs", "close_pairs", "closest_distance", "pairs_within_reach"]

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


def pairs_within_reach(x: np.ndarray, reach: np.ndarray, quantile: float = 0.9):
    """Index arrays ``(i, j)``, ``i < j``, of the pairs with ``|x_i - x_j| <= reach_i +
    reach_j``: each member reaches as far as its own state allows (a barrier row binds
    only within the sum of its members' reaches), sorted by ``(i, j)``.

    One radius for every pair (twice the largest reach) lists the pairs of the slowest
    members as if they were the fastest. Here the k-d tree lists the pairs within
    twice the ``quantile`` of the reaches, which hold every pair of two members below it,
    and a ball query around each member above it adds the pairs it reaches; the exact
    test then keeps those within their sum. At 1,000 members in steady flight: about
    a tenth of the pairs of the single radius.

    Parameters
    ----------
    x : (M, n) array, m
    reach : (M,) array, m (finite, >= 0)
    quantile : float
        Where the reaches are split between the pair query and the ball queries.
    """
    m = x.shape[0]
    if m < 2:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty.copy()
    if m < ALL_PAIRS_BELOW:
        i, j = all_pairs(m)
        d = x[i] - x[j]
        keep = np.einsum("pk,pk->p", d, d) <= (reach[i] + reach[j]) ** 2
        return i[keep], j[keep]
    cut = float(np.quantile(reach, quantile))
    tree = cKDTree(x)
    near = tree.query_pairs(2.0 * cut, output_type="ndarray").reshape(-1, 2)
    parts = [near.astype(np.int64)]
    far = np.flatnonzero(reach > cut)
    if far.size:
        # every member within reach of a far one, as arrays (no per-member lists)
        found = cKDTree(x[far]).sparse_distance_matrix(
            tree, float(reach[far].max() + reach.max()), output_type="ndarray"
        )
        a, b = far[found["i"]], found["j"].astype(np.int64)
        keep = (a != b) & ((reach[b] <= cut) | (a < b))  # a pair of two far ones once
        a, b = a[keep], b[keep]
        parts.append(np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1))
    found = np.concatenate(parts)
    d = x[found[:, 0]] - x[found[:, 1]]
    limit = reach[found[:, 0]] + reach[found[:, 1]]
    found = found[np.einsum("pk,pk->p", d, d) <= limit * limit]
    if found.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty.copy()
    key = np.sort(found[:, 0] * m + found[:, 1])  # sorted by (i, j)
    key = key[np.concatenate([[True], key[1:] != key[:-1]])]  # both queries' pairs once
    return key // m, key % m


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
