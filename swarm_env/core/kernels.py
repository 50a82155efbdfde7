"""Compiled kernels for large swarms: the all-pairs interaction (3)-(4), its time
derivative along the motion, and the pairs whose barrier row can bind.

The attraction ``B / r`` never decays, so no cut-off radius is exact: every member
feels every other. numpy evaluates the law on the full ``(M, M)`` matrix; at ``M = 1000``
that is a million pairs through a dozen array passes (about 24 ms here). The kernels
below keep everything in registers, with no temporaries; numba compiles them on first
use (cached on disk); without numba the numpy law is used at every size.

**The plane** (every scenario of the package) has a vectorised kernel: each member sums
over all the others in two unit-stride loops (``j < i`` and ``j > i``) that the compiler
turns into SIMD lanes, with the float sums reassociated (``fastmath``: the lanes add in
another order, so the result agrees with the numpy law to rounding, not bit for bit) and
no Python error model on the division (a zero distance gives ``inf`` instead of a
branch). That does every pair twice, against once for the scalar kernel that applies
each pair to both members, and is still about 3.5x faster at ``M = 1000``: a store to
``out[j]`` inside the loop, as Newton's third law needs, keeps the compiler from
vectorising. The smallest squared distance comes with it: squares are non-negative, and
non-negative doubles order as their bit patterns read as integers, so the minimum is
an integer reduction over a row buffer, which vectorises where a float ``min`` does not.

**Other dimensions** use the scalar kernel (each pair once, both members).

The numpy law is kept below :data:`KERNEL_FROM` members: there it is as fast, and its
results are the ones the published runs below that size were made with.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_env.errors import CallOrderError

__all__ = [
    "KERNEL_FROM",
    "available",
    "barrier_candidates",
    "pair_interaction",
    "pair_interaction_rate",
]

#: Member count from which :func:`pair_interaction` is used (when numba is installed).
KERNEL_FROM = 64

try:  # pragma: no cover - import guard
    from numba import njit
except ImportError:  # pragma: no cover - numba missing: numpy everywhere
    njit = None

#: Float flags of the plane's kernels: reassociation (the SIMD sums) and contraction
#: (fused multiply-adds); no assumption that values are finite.
_FAST = {"reassoc", "contract", "nsz", "arcp"}
#: The bit pattern of +inf, the largest non-negative double read as an int64.
_INF_BITS = 0x7FF0000000000000


def _pair_interaction(x: np.ndarray, repulsion: float, attraction: float):
    """Each pair once, applied to both members (any dimension)."""
    m, n = x.shape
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


def _plane(x0: np.ndarray, x1: np.ndarray, repulsion: float, attraction: float):
    """The plane's vectorised kernel (module docstring): ``u_in`` and the smallest
    squared distance, from the coordinates as two contiguous arrays."""
    m = x0.shape[0]
    out = np.zeros((m, 2))
    row = np.empty(m)  # squared distances to the members before i
    bits = row.view(np.int64)
    best = _INF_BITS
    for i in range(m):
        xi0, xi1 = x0[i], x1[i]
        s0 = 0.0
        s1 = 0.0
        for j in range(i):
            d0 = xi0 - x0[j]
            d1 = xi1 - x1[j]
            r2 = d0 * d0 + d1 * d1
            row[j] = r2
            inv = 1.0 / math.sqrt(r2)
            c = (repulsion * inv - attraction) * inv
            s0 += c * d0
            s1 += c * d1
        for j in range(i + 1, m):
            d0 = xi0 - x0[j]
            d1 = xi1 - x1[j]
            inv = 1.0 / math.sqrt(d0 * d0 + d1 * d1)
            c = (repulsion * inv - attraction) * inv
            s0 += c * d0
            s1 += c * d1
        out[i, 0] = s0
        out[i, 1] = s1
        for j in range(i):  # every pair once, as j < i
            b = bits[j]
            best = b if b < best else best
    row[0] = 0.0
    bits[0] = best
    return out, row[0]


def _pair_interaction_rate(x: np.ndarray, v: np.ndarray, repulsion: float, attraction: float):
    """``d u_in / dt`` at ``(x, v)``: per pair ``c dv + (c'(r) / r) (dx . dv) dx`` with
    ``c = A / r^2 - B / r`` and ``c'(r) / r = -2 A / r^4 + B / r^3`` (each pair once,
    any dimension)."""
    m, n = x.shape
    out = np.zeros((m, n))
    for i in range(m):
        for j in range(i + 1, m):
            r2 = 0.0
            dd = 0.0
            for k in range(n):
                d = x[i, k] - x[j, k]
                r2 += d * d
                dd += d * (v[i, k] - v[j, k])
            if r2 <= 0.0:
                continue  # coincident: the interaction's caller raises
            inv_r2 = 1.0 / r2
            inv_r = math.sqrt(inv_r2)
            c = repulsion * inv_r2 - attraction * inv_r
            q = (attraction * inv_r - 2.0 * repulsion * inv_r2) * inv_r2 * dd
            for k in range(n):
                f = c * (v[i, k] - v[j, k]) + q * (x[i, k] - x[j, k])
                out[i, k] += f
                out[j, k] -= f
    return out


def _plane_rate(x0, x1, v0, v1, repulsion: float, attraction: float):
    """:func:`_pair_interaction_rate` in the plane, vectorised as :func:`_plane`."""
    m = x0.shape[0]
    out = np.zeros((m, 2))
    for i in range(m):
        xi0, xi1, vi0, vi1 = x0[i], x1[i], v0[i], v1[i]
        s0 = 0.0
        s1 = 0.0
        for lo, hi in ((0, i), (i + 1, m)):  # every other member
            for j in range(lo, hi):
                d0 = xi0 - x0[j]
                d1 = xi1 - x1[j]
                e0 = vi0 - v0[j]
                e1 = vi1 - v1[j]
                inv2 = 1.0 / (d0 * d0 + d1 * d1)
                inv = math.sqrt(inv2)
                c = (repulsion * inv - attraction) * inv
                q = (attraction * inv - 2.0 * repulsion * inv2) * inv2 * (d0 * e0 + d1 * e1)
                s0 += c * e0 + q * d0
                s1 += c * e1 + q * d1
        out[i, 0] = s0
        out[i, 1] = s1
    return out


def _barrier_candidates(x, v, a, jerk, gain, damping, reach, bound, distance, a1, a2, tau):
    """The pairs ``i < j`` within ``reach_i + reach_j`` whose barrier row
    (:func:`~swarm_env.core.safety.held_barrier`) some force within ``|u| <= bound`` can
    violate, in ``(i, j)`` order, in the plane; a relative tolerance of 1e-9 keeps the
    pairs at the edge (the caller's exact test decides them)."""
    m = x.shape[0]
    k1 = a1 + a2
    k2 = a1 * a2
    scale = 1.0 + tau * k1
    d2 = distance * distance
    ii = np.empty(m * (m - 1) // 2, dtype=np.int64)  # untouched pages cost nothing
    jj = np.empty(m * (m - 1) // 2, dtype=np.int64)
    count = 0
    for i in range(m):
        xi0, xi1, ri = x[i, 0], x[i, 1], reach[i]
        for j in range(i + 1, m):
            d0 = xi0 - x[j, 0]
            d1 = xi1 - x[j, 1]
            r2 = d0 * d0 + d1 * d1
            lim = ri + reach[j]
            if r2 > lim * lim:
                continue
            e0 = v[i, 0] - v[j, 0]
            e1 = v[i, 1] - v[j, 1]
            f0 = a[i, 0] - a[j, 0]
            f1 = a[i, 1] - a[j, 1]
            dvdv = e0 * e0 + e1 * e1
            dxdv = d0 * e0 + d1 * e1
            dxda = d0 * f0 + d1 * f1
            rhs = dvdv + dxda + k1 * dxdv + 0.5 * k2 * (r2 - d2)
            dvda = e0 * f0 + e1 * f1
            dxdj = d0 * (jerk[i, 0] - jerk[j, 0]) + d1 * (jerk[i, 1] - jerk[j, 1])
            rhs += tau * (3.0 * dvda + dxdj + k1 * (dvdv + dxda) + k2 * dxdv)
            inv = 1.0 / (scale * math.sqrt(max(r2, 1e-24)))
            rhs *= inv
            t = 3.0 * tau * inv
            ci = (1.0 + tau * (k1 - damping[i])) * inv
            cj = (1.0 + tau * (k1 - damping[j])) * inv
            wi = abs(ci * d0 + t * e0) + abs(ci * d1 + t * e1)
            wj = abs(cj * d0 + t * e0) + abs(cj * d1 + t * e1)
            top = (gain[i] * wi + gain[j] * wj) * bound
            if top - rhs > -1e-9 * (1.0 + abs(rhs) + top):
                ii[count] = i
                jj[count] = j
                count += 1
    return ii[:count].copy(), jj[:count].copy()


if njit is not None:
    _compiled = njit(cache=True, nogil=True)(_pair_interaction)
    _compiled_candidates = njit(cache=True, nogil=True, error_model="numpy")(_barrier_candidates)
    _compiled_rate = njit(cache=True, nogil=True)(_pair_interaction_rate)
    _vector = dict(cache=True, nogil=True, fastmath=_FAST, error_model="numpy")
    _compiled_plane = njit(**_vector)(_plane)
    _compiled_plane_rate = njit(**_vector)(_plane_rate)
else:  # pragma: no cover - numba missing
    _compiled = _compiled_rate = _compiled_plane = _compiled_plane_rate = None
    _compiled_candidates = None


def available() -> bool:
    """Whether the compiled kernels can be used (numba is installed)."""
    return _compiled is not None


def _check() -> None:
    if _compiled is None:  # pragma: no cover - guarded by available()
        raise CallOrderError("numba is not installed: call the kernels only if available()")


def pair_interaction(x: np.ndarray, repulsion: float, attraction: float):
    """``u_in`` (M, n) and the smallest squared pair distance, by the compiled kernel.

    Parameters
    ----------
    x : (M, n) float array, m
    repulsion, attraction : float
        ``A`` and ``B`` of (3)-(4).

    Notes
    -----
    Coincident members give a smallest squared distance of 0 (and non-finite forces):
    the caller raises.
    """
    _check()
    x = np.asarray(x, dtype=float)
    if x.shape[1] == 2:
        cols = np.ascontiguousarray(x.T)
        return _compiled_plane(cols[0], cols[1], float(repulsion), float(attraction))
    return _compiled(np.ascontiguousarray(x), float(repulsion), float(attraction))


def pair_interaction_rate(x: np.ndarray, v: np.ndarray, repulsion: float, attraction: float):
    """``d u_in / dt`` (M, n) at positions ``x`` and velocities ``v``, by the compiled
    kernel (distinct positions: the caller has evaluated the interaction there)."""
    _check()
    x = np.asarray(x, dtype=float)
    v = np.asarray(v, dtype=float)
    A, B = float(repulsion), float(attraction)
    if x.shape[1] == 2:
        cx, cv = np.ascontiguousarray(x.T), np.ascontiguousarray(v.T)
        return _compiled_plane_rate(cx[0], cx[1], cv[0], cv[1], A, B)
    return _compiled_rate(np.ascontiguousarray(x), np.ascontiguousarray(v), A, B)


def barrier_candidates(
    x, v, a_free, jerk_free, gain, damping_rate, reach, bound, distance, rates, tau
) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays ``(i, j)`` of the pairs within ``reach_i + reach_j`` whose barrier row
    the box ``|u| <= bound`` might violate (a superset, by a 1e-9 relative tolerance, of
    those it can), every pair tested in the compiled kernel, in the plane: at 1,000
    members about a millisecond, against several for a k-d tree query of the pairs
    within reach, most of which the row test then drops.

    Parameters
    ----------
    x, v, a_free : (M, 2) arrays
    jerk_free : (M, 2) array or None (no hold)
    gain, damping_rate : (M,) arrays (``damping_rate`` None without a hold)
    reach : (M,) array, m
    bound : float, N
    distance : float, m
    rates : (a1, a2), 1/s
    tau : float, s, the hold's lead (:func:`~swarm_env.core.safety.hold_lead`)
    """
    _check()

    def c(arr):
        return np.ascontiguousarray(arr, dtype=float)

    x = c(x)
    jerk = np.zeros_like(x) if jerk_free is None else c(jerk_free)
    beta = np.zeros(x.shape[0]) if damping_rate is None else c(damping_rate)
    return _compiled_candidates(
        x, c(v), c(a_free), jerk, c(gain), beta, c(reach), float(bound), float(distance),
        float(rates[0]), float(rates[1]), float(tau),
    )  # fmt: skip
