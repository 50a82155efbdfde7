"""Safety constraints of the allocation: pairwise barriers and acceleration limits.

The paper's allocation (33) bounds the forces; nothing in it keeps members apart (the
repulsion ``A / r`` alone does not) or keeps the members' paths within what a robot
can follow.  :class:`SafetyConfig` adds both to the same QP, as constraints that are
linear in the forces ``u``.

**Pairwise barrier (second-order control barrier function).**  For members ``i, j``
with ``dx = x_i - x_j``, ``dv = v_i - v_j`` and the barrier ``b = |dx|^2 - D^2``,

    b' = 2 dx . dv,    b'' = 2 |dv|^2 + 2 dx . (a_i - a_j),
    a_i = a0_i + g_i u_i,   a0_i = g_i u_in_i - (b_i / m_i) v_i + d_i / m_i

(``a0`` is the acceleration without control).  Requiring ``b'' + 2 alpha b' + alpha^2 b
>= 0``, with two rates ``b'' + (alpha_1 + alpha_2) b' + alpha_1 alpha_2 b >= 0``, makes
``psi = b' + alpha_1 b`` obey ``psi' + alpha_2 psi >= 0``: from any start with ``psi >= 0``
both ``psi`` and ``b`` stay non-negative, so ``|dx| >= D`` holds for all time (Nguyen &
Sreenath's exponential CBF; Xiao & Belta's high-order CBF).  Divided by ``2 |dx|`` it
is one row of ``G u <= h``:

    -n . (g_i u_i - g_j u_j) <= ( |dv|^2 + dx . (a0_i - a0_j) + (alpha_1 + alpha_2) dx . dv
                                  + alpha_1 alpha_2 (|dx|^2 - D^2) / 2 ) / |dx|,

``n = dx / |dx|``: only the two members' forces along the line between them enter.
A row that no force within the bounds can violate is dropped (a bound on its largest
value over the box decides), so pairs far apart cost nothing.

**Acceleration limit.**  ``|a_i,k| = |a0_i,k + g_i u_i,k| <= a_max`` on every axis,
i.e. tighter bounds on ``u`` shifted by the free acceleration.  The repulsion grows
without bound as members close in; the limit keeps the planned paths within what the
robots' tyres and motors can follow (``docs/robots.md`` measures why it matters).

The constraints are built here, from positions, velocities and parameters; the
allocation (:mod:`swarm_env.allocation`) sees only bounds and rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from swarm_env.core.neighbours import ALL_PAIRS_BELOW, all_pairs, close_pairs, pairs_within_reach
from swarm_env.validation import positive_float

__all__ = [
    "SafetyConfig",
    "acceleration_bounds",
    "barrier_margin",
    "barrier_rows",
    "free_acceleration",
    "speed_rows",
    "traction_rows",
]


@dataclass(frozen=True)
class SafetyConfig:
    """Constraints the safe allocation adds to the bounded QP (33).

    Parameters
    ----------
    distance : float
        ``D``, m: the barrier keeps every pair of members at least this far apart.
        For robots: twice the footprint radius plus a margin for the tracking error.
    rate : float
        ``alpha_2``, 1/s: the rate at which ``psi = b' + alpha_1 b`` may fall to zero.
    approach_rate : float or None
        ``alpha_1``, 1/s (default ``rate``: a double root). The barrier holds from any
        start with ``b' + alpha_1 b >= 0``, i.e. a pair ``r`` apart (``b = r^2 - D^2``)
        closing at ``s`` m/s is covered while ``2 r s <= alpha_1 b``; a larger
        ``alpha_1`` covers faster approaches from the start and brakes them harder.
    acceleration : float or None
        Limit, m/s^2, on every axis of every member's total acceleration (repulsion,
        damping, disturbance and control); None for no limit.
    forward : float or None
        Limit, m/s^2, on each member's acceleration along (and against) its velocity,
        reduced by ``turn_coupling`` times its sideways acceleration:
        ``|a . t| + turn_coupling |a . n| <= forward`` (``t`` the direction of motion,
        ``n`` its normal), as two rows per direction. A differential-drive robot that
        turns has less grip left to speed up or brake (``docs/robots.md``). None for no
        limit; members slower than 0.3 m/s are exempt (their direction is not defined).
    turn_coupling : float
        See ``forward`` (>= 0).
    speed : float or None
        Limit, m/s, on every member's speed, held by a barrier on ``h = speed^2 - |v|^2``:
        ``h' >= -speed_rate h``, i.e. ``t . a <= speed_rate (speed^2 - |v|^2) / (2 |v|)``
        along the direction of motion ``t`` (one row per member, kept only where the
        acceleration box can reach it). A robot whose member outruns its wheels falls
        behind its path, and the barrier's distance no longer covers it. None for no
        limit.
    speed_rate : float
        ``speed_rate`` > 0, 1/s, of the speed barriers.
    min_speed : float or None
        Lower limit, m/s, on every member's speed, by the barrier ``h = |v|^2 -
        min_speed^2``: ``-t . a <= speed_rate (|v|^2 - min_speed^2) / (2 |v|)``. A
        differential-drive robot cannot follow a member that stops and sets off sideways
        (the DFL law is singular at zero speed); None for no limit.

    Raises
    ------
    InvalidValueError
        If a value is not a positive finite number.
    """

    distance: float = 0.6
    rate: float = 3.0
    approach_rate: float | None = None
    acceleration: float | None = None
    forward: float | None = None
    turn_coupling: float = 0.7
    speed: float | None = None
    speed_rate: float = 6.0
    min_speed: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "distance", positive_float("distance", self.distance))
        object.__setattr__(self, "rate", positive_float("rate", self.rate))
        if self.approach_rate is not None:
            rate1 = positive_float("approach_rate", self.approach_rate)
            object.__setattr__(self, "approach_rate", rate1)
        object.__setattr__(self, "speed_rate", positive_float("speed_rate", self.speed_rate))
        for name in ("acceleration", "forward", "speed", "min_speed"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, positive_float(name, getattr(self, name)))
        coupling = positive_float("turn_coupling", self.turn_coupling, allow_zero=True)
        object.__setattr__(self, "turn_coupling", coupling)

    @property
    def first_rate(self) -> float:
        """``alpha_1``, 1/s: ``approach_rate``, or ``rate`` when that is None (a double
        root); the safe set is ``b' + alpha_1 b >= 0``."""
        return self.rate if self.approach_rate is None else self.approach_rate


def free_acceleration(
    gain: np.ndarray,
    damping_rate: np.ndarray,
    mass: np.ndarray,
    v: np.ndarray,
    interaction: np.ndarray,
    disturbance: np.ndarray | None,
) -> np.ndarray:
    """Member accelerations without control, ``g u_in - (b / m) v + d / m``, (M, n), m/s^2.

    Parameters
    ----------
    gain, damping_rate, mass : (M,) arrays
        ``h / m`` (1/kg), ``b / m`` (1/s) and ``m`` (kg).
    v : (M, n) array, m/s
    interaction : (M, n) array, N
        ``u_in`` at the current positions.
    disturbance : (M, n) array or None, N
    """
    acc = gain[:, None] * interaction - damping_rate[:, None] * v
    if disturbance is not None:
        acc = acc + disturbance / mass[:, None]
    return acc


def acceleration_bounds(
    a_free: np.ndarray, gain: np.ndarray, limit: float, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Force bounds tightened so that ``|a_free + g u| <= limit`` on every axis.

    Where even the full force bound cannot bring an axis within the limit, the force is
    pinned at that bound (the most it can do toward the limit).

    Parameters
    ----------
    a_free : (M, n) array, m/s^2
    gain : (M,) array, 1/kg
    limit : float, m/s^2
    lo, hi : (M n,) arrays, N
        Force bounds (member-major, like ``u``).

    Returns
    -------
    lo, hi : (M n,) arrays, N, with ``lo <= hi``.
    """
    g = np.repeat(gain, a_free.shape[1])
    af = a_free.reshape(-1)
    want_lo = (-limit - af) / g
    want_hi = (limit - af) / g
    new_lo = np.maximum(lo, want_lo)
    new_hi = np.minimum(hi, want_hi)
    bad = new_lo > new_hi
    if bad.any():
        pin = np.where(want_lo > hi, hi, lo)  # too fast upward: push down fully, and back
        new_lo = np.where(bad, pin, new_lo)
        new_hi = np.where(bad, pin, new_hi)
    return new_lo, new_hi


def _matrix(cols: np.ndarray, vals: np.ndarray, k: int, dense: bool):
    """The (r, k) matrix whose row ``p`` holds ``vals[p]`` at the columns ``cols[p]`` (each
    row's columns distinct): CSR, or a dense array (cheaper for a few dozen forces)."""
    r, w = cols.shape
    if dense:
        G = np.zeros((r, k))
        G[np.arange(r)[:, None], cols] = vals
        return G
    return sp.csr_matrix((vals.ravel(), cols.ravel(), np.arange(r + 1) * w), shape=(r, k))


def barrier_margin(
    x: np.ndarray, v: np.ndarray, distance: float, rate: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``psi = b' + alpha b`` (``b = |dx|^2 - D^2``) of the pairs where it can be negative.

    A pair ``r`` apart has ``psi >= -2 r |dv| + alpha (r^2 - D^2)``, which is positive
    beyond ``r* = (s + sqrt(s^2 + alpha^2 D^2)) / alpha`` for ``s`` the largest relative
    speed; only pairs within ``r*`` are returned (found by :func:`close_pairs`).

    Returns
    -------
    psi : (p,) array, m^2/s
    i, j : (p,) int arrays
        The pairs, ``i < j``.
    """
    dev = v - v.mean(axis=0)
    s = 2.0 * float(np.sqrt(np.einsum("ij,ij->i", dev, dev).max())) if len(v) else 0.0
    reach = (s + math.sqrt(s * s + (rate * distance) ** 2)) / rate
    i, j = close_pairs(x, reach * (1.0 + 1e-9))
    dx, dv = x[i] - x[j], v[i] - v[j]
    b = np.einsum("pk,pk->p", dx, dx) - distance**2
    return 2.0 * np.einsum("pk,pk->p", dx, dv) + rate * b, i, j


def barrier_rows(
    x: np.ndarray,
    v: np.ndarray,
    a_free: np.ndarray,
    gain: np.ndarray,
    config: SafetyConfig,
    lo: np.ndarray,
    hi: np.ndarray,
    dense: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Rows ``G u <= h`` of the pairwise barriers that the box ``[lo, hi]`` can violate.

    Parameters
    ----------
    x, v : (M, n) arrays, m and m/s
    a_free : (M, n) array, m/s^2
        Accelerations without control (:func:`free_acceleration`).
    gain : (M,) array, 1/kg
    config : SafetyConfig
    lo, hi : (M n,) arrays, N
        Force bounds (``+-inf`` allowed).

    Returns
    -------
    (G, h, pairs) or None
        ``G`` (r, M n) sparse (CSR, 2 n nonzeros a row; a dense array with ``dense``),
        ``h`` (r,) in m/s^2 and
        ``pairs`` (r, 2) member indices; None
        when no pair can be brought to violate its barrier.
    """
    m, n = x.shape
    a1, a2 = config.first_rate, config.rate
    bound = float(np.max(np.maximum(np.abs(lo), np.abs(hi))))
    # Neighbour search: with s_i = |v_i - vbar| and e_i = |a_i - abar| (about the swarm's
    # means), a pair has |dv| <= s_i + s_j and |da| <= e_i + e_j, so its row
    # ``rhs >= (a1 a2 (r^2 - D^2) / 2) / r - |da| - (a1 + a2) |dv|`` can exceed its largest
    # value over the box, ``(g_i + g_j) sqrt(n) max|bound|``, only within
    # ``r*(c_i + c_j)``, ``c_i = g_i sqrt(n) max|bound| + e_i + (a1 + a2) s_i`` and
    # ``r*(c) = (c + sqrt(c^2 + (a1 a2 D)^2)) / (a1 a2)``. As ``r*(c_i + c_j) <= r*(c_i) +
    # r*(c_j)`` (the triangle inequality on ``(c, a1 a2 D)``), each member's reach
    # ``r*(c_i)`` bounds its part: the pairs farther apart than the sum cannot bind and
    # are never formed.
    if np.isfinite(bound) and m >= ALL_PAIRS_BELOW:
        dv = v - v.mean(axis=0)
        da = a_free - a_free.mean(axis=0)
        speed = np.sqrt(np.einsum("ij,ij->i", dv, dv))
        accel = np.sqrt(np.einsum("ij,ij->i", da, da))
        c = gain * (math.sqrt(n) * bound) + accel + (a1 + a2) * speed
        k2 = a1 * a2
        reach_i = (c + np.sqrt(c * c + (k2 * config.distance) ** 2)) / k2
        i, j = pairs_within_reach(x, reach_i * (1.0 + 1e-9))
    else:
        i, j = all_pairs(m)
    if i.size == 0:
        return None
    state = np.concatenate([x, v, a_free], axis=1)
    diff = (state[i] - state[j]).reshape(-1, 3, n)  # (pairs, [dx, dv, da], n)
    dx = diff[:, 0]
    dots = np.einsum("pk,pqk->pq", dx, diff)  # dx.dx, dx.dv, dx.da
    dvdv = np.einsum("pk,pk->p", diff[:, 1], diff[:, 1])
    r2 = dots[:, 0]
    r = np.sqrt(r2)
    rhs = dvdv + dots[:, 2] + (a1 + a2) * dots[:, 1]
    rhs += 0.5 * a1 * a2 * (r2 - config.distance**2)
    rhs /= r
    nrm = dx / r[:, None]
    # A row can bind only if some force within the box makes its left side exceed h. Its
    # largest value over the box is at most (g_i + g_j) |n|_1 max|bound| (the exact value,
    # sum_k max(c_k lo_k, c_k hi_k), needs more work for little gain): rows below that
    # are dropped, a few that could not bind are kept (harmless).
    if np.isfinite(bound):
        reach = (gain[i] + gain[j]) * np.abs(nrm).sum(axis=1) * bound
        keep = np.flatnonzero(reach > rhs)
    else:  # an unbounded force can violate any row
        keep = np.arange(i.size)
    if keep.size == 0:
        return None
    ik, jk = i[keep], j[keep]
    nk = nrm[keep]
    # Sparse rows: each touches the 2 n forces of its two members.
    cols = np.concatenate([ik[:, None] * n + np.arange(n), jk[:, None] * n + np.arange(n)], axis=1)
    vals = np.concatenate([-gain[ik][:, None] * nk, gain[jk][:, None] * nk], axis=1)
    return _matrix(cols, vals, m * n, dense), rhs[keep], np.stack([ik, jk], axis=1)


def traction_rows(
    v: np.ndarray, a_free: np.ndarray, gain: np.ndarray, config: SafetyConfig, dense: bool = False
) -> tuple[np.ndarray, np.ndarray] | None:
    """Rows ``G u <= h`` keeping ``|a . t| + c |a . n| <= forward`` for every moving member.

    ``a = a_free + g u`` is the member's acceleration, ``t`` its direction of motion and
    ``n`` the normal; the four sign combinations give four rows per member.

    Parameters
    ----------
    v : (M, n) array, m/s (n = 2)
    a_free : (M, n) array, m/s^2
    gain : (M,) array, 1/kg
    config : SafetyConfig
        With ``forward`` set.

    Returns
    -------
    (G, h, ids) with ``G`` (4 M', M n) sparse (CSR; dense with ``dense``) and each row's
    id ``sign pair * M + member`` (the same row on every call), or None when no member
    moves faster than 0.3 m/s.
    """
    m, n = v.shape
    if config.forward is None or n != 2:
        return None
    speed = np.sqrt(np.einsum("ij,ij->i", v, v))
    moving = np.flatnonzero(speed > 0.3)
    if moving.size == 0:
        return None
    t = v[moving] / speed[moving, None]
    nrm = np.stack([-t[:, 1], t[:, 0]], axis=1)
    c = config.turn_coupling
    signs = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]])
    # direction d = s_t t + s_n c n for each of the four sign pairs: d . a <= forward
    dirs = signs[:, 0, None, None] * t[None] + signs[:, 1, None, None] * c * nrm[None]
    dirs = dirs.reshape(-1, 2)  # (4 M', 2), member-minor
    members = np.tile(moving, 4)
    cols = members[:, None] * n + np.arange(n)
    G = _matrix(cols, gain[members][:, None] * dirs, m * n, dense)
    h = config.forward - np.einsum("pk,pk->p", dirs, a_free[members])
    return G, h, np.repeat(np.arange(4), moving.size) * m + members


def speed_rows(
    v: np.ndarray,
    a_free: np.ndarray,
    gain: np.ndarray,
    config: SafetyConfig,
    reach: float,
    dense: bool = False,
) -> tuple[sp.csr_matrix | np.ndarray, np.ndarray] | None:
    """Rows ``G u <= h`` of the speed barriers, along each member's direction ``t``:

    ``t . (a_free + g u) <= rate (S^2 - |v|^2) / (2|v|)`` (at most ``S = speed``) and
    ``-t . (a_free + g u) <= rate (|v|^2 - s^2) / (2|v|)`` (at least ``s = min_speed``).

    Parameters
    ----------
    v : (M, n) array, m/s
    a_free : (M, n) array, m/s^2
    gain : (M,) array, 1/kg
    config : SafetyConfig
    reach : float, m/s^2
        The largest acceleration per axis the box allows (rows it cannot reach are
        dropped).

    Returns
    -------
    (G, h, ids) with ``G`` (r, M n) sparse (a row per member and limit it can reach; dense
    with ``dense``) and each row's id ``limit * M + member``, or None.
    """
    m, n = v.shape
    speed = np.sqrt(np.einsum("ij,ij->i", v, v))
    moving = speed > 1e-9
    t = np.zeros_like(v)
    t[moving] = v[moving] / speed[moving, None]
    rate, sv = config.speed_rate, np.where(moving, speed, 1.0)
    parts = []
    if config.speed is not None:
        parts.append((1.0, rate * (config.speed**2 - speed**2) / (2.0 * sv)))
    if config.min_speed is not None:
        parts.append((-1.0, rate * (speed**2 - config.min_speed**2) / (2.0 * sv)))
    rows, dirs, limits, ids = [], [], [], []
    for sign, limit in parts:
        # sign t . a <= |t|_1 reach: rows with a larger limit cannot bind
        keep = np.flatnonzero(moving & (np.abs(t).sum(axis=1) * reach > limit))
        rows.append(keep)
        ids.append((0 if sign > 0 else 1) * m + keep)
        dirs.append(sign * t[keep])
        limits.append(limit[keep])
    if not parts or sum(r.size for r in rows) == 0:
        return None
    keep, d, limit = np.concatenate(rows), np.concatenate(dirs), np.concatenate(limits)
    cols = keep[:, None] * n + np.arange(n)
    G = _matrix(cols, gain[keep][:, None] * d, m * n, dense)
    return G, limit - np.einsum("pk,pk->p", d, a_free[keep]), np.concatenate(ids)
