"""Barrier rows between members and fixed points (a failed robot, an obstacle).

A fixed point ``p`` is a member that never moves and takes no force: with ``dx = x_i - p``
the pairwise barrier of :mod:`swarm_env.core.safety`, ``b = |dx|^2 - D^2`` and
``b'' + (alpha_1 + alpha_2) b' + alpha_1 alpha_2 b >= 0``, becomes one row in member
``i``'s force alone:

    -n . g_i u_i <= ( |v_i|^2 + dx . a0_i + (alpha_1 + alpha_2) dx . v_i
                      + alpha_1 alpha_2 (|dx|^2 - D^2) / 2 ) / |dx|,

``n = dx / |dx|``, with the same rates, the same safe set (``b' + alpha_1 b >= 0``) and the
same guarantee as a pair of members. A member sweeping past a fixed point closes in at
the swarm's speed (5 m/s on the circle), not at the few m/s members close in on each
other, so these rows bind from farther away and ask for more braking than the pair rows
(``docs/robustness.md``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from swarm_env.core.safety import SafetyConfig
from swarm_env.validation import finite_array

__all__ = ["obstacle_rows"]


def obstacle_rows(
    x: np.ndarray,
    v: np.ndarray,
    a_free: np.ndarray,
    gain: np.ndarray,
    obstacles: np.ndarray,
    config: SafetyConfig,
    lo: np.ndarray,
    hi: np.ndarray,
    dense: bool = False,
) -> tuple[sp.csr_matrix | np.ndarray, np.ndarray] | None:
    """Rows ``G u <= h`` keeping every member ``config.distance`` from every fixed point.

    Parameters
    ----------
    x, v, a_free : (M, n) arrays, m, m/s, m/s^2
        Members' positions, velocities and accelerations without control.
    gain : (M,) array, 1/kg
    obstacles : (k, n) array, m
        The fixed points.
    config : SafetyConfig
    lo, hi : (M n,) arrays, N
        Force bounds: rows no force within them can violate are dropped.
    dense : bool
        Return ``G`` as a dense array (cheaper for a few dozen forces) instead of CSR.

    Returns
    -------
    (G, h) with ``G`` (r, M n) sparse (``n`` nonzeros a row; dense with ``dense``), or None
    when no row can bind.
    """
    m, n = x.shape
    pts = finite_array("obstacles", obstacles, (None, n))
    if pts.shape[0] == 0:
        return None
    a1, a2 = config.first_rate, config.rate
    i = np.repeat(np.arange(m), pts.shape[0])
    dx = x[i] - np.tile(pts, (m, 1))
    r2 = np.einsum("pk,pk->p", dx, dx)
    r = np.sqrt(r2)
    vi = v[i]
    rhs = np.einsum("pk,pk->p", vi, vi) + np.einsum("pk,pk->p", dx, a_free[i])
    rhs += (a1 + a2) * np.einsum("pk,pk->p", dx, vi) + 0.5 * a1 * a2 * (r2 - config.distance**2)
    rhs /= r
    nrm = dx / r[:, None]
    # a row can bind only if some force in the box makes its left side exceed h
    bound = np.maximum(np.abs(lo), np.abs(hi)).reshape(m, n).max(axis=1)[i]
    reach = gain[i] * np.abs(nrm).sum(axis=1) * bound
    keep = np.flatnonzero(~np.isfinite(reach) | (reach > rhs))
    if keep.size == 0:
        return None
    ik = i[keep]
    cols = ik[:, None] * n + np.arange(n)
    vals = -gain[ik][:, None] * nrm[keep]
    if dense:
        G = np.zeros((keep.size, m * n))
        G[np.arange(keep.size)[:, None], cols] = vals
        return G, rhs[keep]
    indptr = np.arange(keep.size + 1) * n
    return sp.csr_matrix((vals.ravel(), cols.ravel(), indptr), shape=(keep.size, m * n)), rhs[keep]
