"""The all-pairs interaction (3)-(4) as a compiled kernel, for large swarms.

The attraction ``B / r`` never decays, so no cut-off radius is exact: every member
feels every other. numpy evaluates the law on the full ``(M, M)`` matrix; at ``M = 1000``
that is a million pairs through a dozen array passes (about 24 ms here). The kernel
below visits each pair once, applies it to both members (Newton's third law) and keeps
everything in registers: about 10x less work and no temporaries. numba compiles it on
first use (cached on disk); without numba the numpy law is used at every size.

The numpy law is kept below :data:`KERNEL_FROM` members: there it is as fast, and its
results are the ones every published run was made with (the kernel sums in another
order, so it agrees to rounding, not bit for bit).
"""

from __future__ import annotations

import math

import numpy as np

from swarm_env.errors import CallOrderError

__all__ = ["KERNEL_FROM", "available", "pair_interaction"]

#: Member count from which :func:`pair_interaction` is used (when numba is installed).
KERNEL_FROM = 64

try:  # pragma: no cover - import guard
    from numba import njit
except ImportError:  # pragma: no cover - numba missing: numpy everywhere
    njit = None


def _pair_interaction(x: np.ndarray, repulsion: float, attraction: float):
    m, n = x.shape
    if n == 2:
        return _pair_interaction_plane(x, repulsion, attraction)
    out = np.zeros((m, n))
    r2_min = math.inf
    for i in range(m):
        for j in range(i + 1, m):
            r2 = 0.0
            for k in range(n):
                d = x[i, k] - x[j, k]
                r2 += d * d
            if r2 < r2_min:
                r2_min = r2
            if r2 <= 0.0:
                continue  # coincident: the caller raises
            c = repulsion / r2 - attraction / math.sqrt(r2)
            for k in range(n):
                f = c * (x[i, k] - x[j, k])
                out[i, k] += f
                out[j, k] -= f
    return out, r2_min


def _pair_interaction_plane(x: np.ndarray, repulsion: float, attraction: float):
    """:func:`_pair_interaction` in the plane, member ``i``'s sum kept in registers
    across its pairs (the same operations in the same order: the same bits; stored to
    ``out`` once per member instead of once per pair, which the compiler cannot do
    itself, as ``out[i]`` and ``out[j]`` might alias for all it knows)."""
    m = x.shape[0]
    out = np.zeros((m, 2))
    r2_min = math.inf
    for i in range(m):
        xi0, xi1 = x[i, 0], x[i, 1]
        s0, s1 = out[i, 0], out[i, 1]
        for j in range(i + 1, m):
            d0 = xi0 - x[j, 0]
            d1 = xi1 - x[j, 1]
            r2 = 0.0
            r2 += d0 * d0
            r2 += d1 * d1
            if r2 < r2_min:
                r2_min = r2
            if r2 <= 0.0:
                continue  # coincident: the caller raises
            c = repulsion / r2 - attraction / math.sqrt(r2)
            f0 = c * d0
            f1 = c * d1
            s0 += f0
            s1 += f1
            out[j, 0] -= f0
            out[j, 1] -= f1
        out[i, 0], out[i, 1] = s0, s1
    return out, r2_min


if njit is not None:  # the plane's kernel first: the general one calls it
    _pair_interaction_plane = njit(cache=True, nogil=True)(_pair_interaction_plane)
_compiled = None if njit is None else njit(cache=True, nogil=True)(_pair_interaction)


def available() -> bool:
    """Whether the compiled kernel can be used (numba is installed)."""
    return _compiled is not None


def pair_interaction(x: np.ndarray, repulsion: float, attraction: float):
    """``u_in`` (M, n) and the smallest squared pair distance, by the compiled kernel.

    Parameters
    ----------
    x : (M, n) float array, m (C-contiguous)
    repulsion, attraction : float
        ``A`` and ``B`` of (3)-(4).
    """
    if _compiled is None:  # pragma: no cover - guarded by available()
        raise CallOrderError("numba is not installed: call pair_interaction only if available()")
    return _compiled(np.ascontiguousarray(x, dtype=float), float(repulsion), float(attraction))
