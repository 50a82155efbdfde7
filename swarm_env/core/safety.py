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

from swarm_env.core import kernels
from swarm_env.core.neighbours import ALL_PAIRS_BELOW, all_pairs, close_pairs, pairs_within_reach
from swarm_env.errors import InvalidValueError
from swarm_env.validation import positive_float

__all__ = [
    "SafetyConfig",
    "acceleration_bounds",
    "barrier_margin",
    "barrier_rows",
    "free_acceleration",
    "free_jerk",
    "held_barrier",
    "hold_lead",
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
    sampled : bool or None
        True: ask the pair and fixed-point barriers of the force held over the control
        period (zero-order hold), at the lead of :func:`hold_lead`, rather than at the
        tick's instant only (the continuous-time condition met at each tick still lets a
        pair drift inside ``D`` while the force is held, by about 0.1 mm at 1,000 point
        masses; ``docs/scale.md``). False: the instant's condition. None (default): held
        where the members are the bodies (the swarm model's own loop, whose ``D`` is the
        distance to keep), the instant's for the robots' two-loop scheme, whose ``D``
        keeps 0.1 m over the robots' collision distance for tracking errors
        (:func:`~swarm_env.scenarios.wmr_circle.build_two_loop`).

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
    sampled: bool | None = None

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
        if self.sampled is not None and not isinstance(self.sampled, bool):
            raise InvalidValueError(f"sampled must be True, False or None, got {self.sampled!r}")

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


def hold_lead(hold: float, rate: float) -> float:
    """``tau``, s: the lead at which the barrier condition is asked of a force held ``hold``
    s (zero-order hold).

    With ``psi = b' + alpha_1 b`` and ``L = psi' + alpha_2 psi``, ``psi`` falls over the hold
    no faster than ``e^(-alpha_2 s)`` exactly when ``int_0^hold e^(alpha_2 s) L(s) ds >= 0``.
    To first order in the hold, ``L(s) = L + s L'`` and that integral is ``L + tau L'``
    (times a positive factor) with ``tau = hold / (1 - e^(-alpha_2 hold)) - 1 / alpha_2``
    (``hold / 2`` as ``alpha_2 hold -> 0``). 0 for no hold.
    """
    if hold <= 0.0:
        return 0.0
    x = rate * hold
    if x < 1e-6:
        return 0.5 * hold
    return hold / -math.expm1(-x) - 1.0 / rate


def held_barrier(
    dx: np.ndarray,
    dv: np.ndarray,
    da: np.ndarray,
    dj: np.ndarray | None,
    distance: float | np.ndarray,
    rates: tuple[float, float],
    tau: float = 0.0,
    damping_i: np.ndarray | float = 0.0,
    damping_j: np.ndarray | float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Right sides and directions of barrier rows ``-w_i . g_i u_i + w_j . g_j u_j <= h``.

    For ``b = |dx|^2 - D^2`` and ``L = b'' + (a1 + a2) b' + a1 a2 b`` the row is
    ``L + tau L' >= 0`` (:func:`hold_lead`), divided by ``2 |dx| (1 + tau (a1 + a2))`` so
    that ``w = n`` without a hold. With the forces held, ``a_i = a0_i + g_i u_i`` and
    ``a_i' = j0_i - beta_i g_i u_i`` (``j0`` the jerk without control, ``beta`` the damping
    rate ``b / m``), so

        L' = 6 dv . da + 2 dx . da' + (a1 + a2) (2 |dv|^2 + 2 dx . da) + 2 a1 a2 dx . dv

    is affine in the forces too: ``w_i = ((1 + tau (a1 + a2 - beta_i)) n + 3 tau dv / |dx|)
    / (1 + tau (a1 + a2))``.

    Parameters
    ----------
    dx, dv, da : (p, n) arrays
        Relative position, velocity and acceleration without control, ``i`` minus ``j``.
    dj : (p, n) array or None
        Relative jerk without control (needed when ``tau > 0``).
    distance : float or (p,) array, m
    rates : (a1, a2), 1/s
    tau : float, s
    damping_i, damping_j : float or (p,) arrays, 1/s

    Returns
    -------
    h : (p,) array, m/s^2
    w_i, w_j : (p, n) arrays
    """
    a1, a2 = rates
    k1, k2 = a1 + a2, a1 * a2
    r2 = np.einsum("pk,pk->p", dx, dx)
    r = np.sqrt(np.maximum(r2, 1e-24))
    dvdv = np.einsum("pk,pk->p", dv, dv)
    dxdv = np.einsum("pk,pk->p", dx, dv)
    dxda = np.einsum("pk,pk->p", dx, da)
    rhs = dvdv + dxda + k1 * dxdv + 0.5 * k2 * (r2 - np.square(distance))
    nrm = dx / r[:, None]
    if tau <= 0.0:
        return rhs / r, nrm, nrm
    lead = 3.0 * np.einsum("pk,pk->p", dv, da) + np.einsum("pk,pk->p", dx, dj)
    rhs += tau * (lead + k1 * (dvdv + dxda) + k2 * dxdv)
    scale = 1.0 + tau * k1
    tilt = (3.0 * tau / scale) * dv / r[:, None]
    w_i = ((1.0 + tau * (k1 - np.asarray(damping_i))) / scale)[..., None] * nrm + tilt
    w_j = ((1.0 + tau * (k1 - np.asarray(damping_j))) / scale)[..., None] * nrm + tilt
    return rhs / (r * scale), w_i, w_j


def free_jerk(
    gain: np.ndarray, damping_rate: np.ndarray, a_free: np.ndarray, interaction_rate: np.ndarray
) -> np.ndarray:
    """Member jerks without control, ``g d(u_in)/dt - (b / m) a_free``, (M, n), m/s^3 (the
    disturbance held)."""
    return gain[:, None] * interaction_rate - damping_rate[:, None] * a_free


def barrier_rows(
    x: np.ndarray,
    v: np.ndarray,
    a_free: np.ndarray,
    gain: np.ndarray,
    config: SafetyConfig,
    lo: np.ndarray,
    hi: np.ndarray,
    dense: bool = False,
    *,
    hold: float = 0.0,
    jerk_free: np.ndarray | None = None,
    damping_rate: np.ndarray | None = None,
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
    hold : float, s
        How long the forces are held (the control period): the condition is asked at the
        lead :func:`hold_lead` (:func:`held_barrier`). 0: at the instant only.
    jerk_free : (M, n) array, m/s^3
        Jerks without control (:func:`free_jerk`), needed with a hold.
    damping_rate : (M,) array, 1/s
        ``b / m``, needed with a hold.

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
    tau = hold_lead(hold, a2)
    held = tau > 0.0  # the rows asked of the held force
    if held and (jerk_free is None or damping_rate is None):
        raise InvalidValueError("barrier_rows with a hold needs jerk_free and damping_rate")
    bound = float(np.max(np.maximum(np.abs(lo), np.abs(hi))))
    # Neighbour search: with s_i = |v_i - vbar|, e_i = |a_i - abar| and f_i = |j_i - jbar|
    # (about the swarm's means), a pair has |dv| <= s_i + s_j, |da| <= e_i + e_j and
    # |dj| <= f_i + f_j, so (held_barrier, r >= D, S = 1 + tau (a1 + a2)) its row's
    # ``h >= (a1 a2 / S) (r^2 - D^2) / (2 r) - |da| - ((a1 + a2 + tau a1 a2) / S) |dv|
    # - (3 tau / (S D)) |dv| |da| - (tau / S) |dj|`` can exceed its largest value over the
    # box, ``(g_i |w_i|_1 + g_j |w_j|_1) max|bound|``, only within ``r*(c_i + c_j)``, with
    # every cross term bounded by the swarm's largest e and g, ``c_i`` linear in the
    # member's own s, e, f and ``r*(c) = (c + sqrt(c^2 + (k D)^2)) / k``, ``k = a1 a2 / S``.
    # As ``r*(c_i + c_j) <= r*(c_i) + r*(c_j)`` (the triangle inequality on ``(c, k D)``),
    # each member's reach ``r*(c_i)`` bounds its part: the pairs farther apart than the
    # sum cannot bind and are never formed. Without a hold, ``c_i = g_i sqrt(n) max|bound|
    # + e_i + (a1 + a2) s_i``.
    if np.isfinite(bound) and m >= ALL_PAIRS_BELOW:
        dv = v - v.mean(axis=0)
        da = a_free - a_free.mean(axis=0)
        speed = np.sqrt(np.einsum("ij,ij->i", dv, dv))
        accel = np.sqrt(np.einsum("ij,ij->i", da, da))
        push = gain * (math.sqrt(n) * bound)
        if held:
            scale = 1.0 + tau * (a1 + a2)
            dj_mean = jerk_free - jerk_free.mean(axis=0)
            jerk = np.sqrt(np.einsum("ij,ij->i", dj_mean, dj_mean))
            cross = 2.0 * float(accel.max()) + 2.0 * math.sqrt(n) * bound * float(gain.max())
            c = (
                push * np.abs(1.0 + tau * (a1 + a2 - damping_rate))
                + tau * jerk
                + (a1 + a2 + tau * a1 * a2) * speed
                + (3.0 * tau / config.distance) * cross * speed
            ) / scale + accel
            k2 = a1 * a2 / scale
        else:
            c = push + accel + (a1 + a2) * speed
            k2 = a1 * a2
        reach_i = (c + np.sqrt(c * c + (k2 * config.distance) ** 2)) / k2 * (1.0 + 1e-9)
        if n == 2 and kernels.available():  # every pair, the row's test in the kernel
            i, j = kernels.barrier_candidates(
                x, v, a_free, jerk_free, gain, damping_rate, reach_i, bound,
                config.distance, (a1, a2), tau,
            )  # fmt: skip
        else:
            i, j = pairs_within_reach(x, reach_i)
    else:
        i, j = all_pairs(m)
    if i.size == 0:
        return None
    parts = [x, v, a_free, jerk_free] if held else [x, v, a_free]
    state = np.concatenate(parts, axis=1)
    diff = (state[i] - state[j]).reshape(-1, len(parts), n)  # (pairs, [dx, dv, da, dj], n)
    dj = diff[:, 3] if held else None
    beta_i, beta_j = (damping_rate[i], damping_rate[j]) if held else (0.0, 0.0)
    rhs, w_i, w_j = held_barrier(
        diff[:, 0], diff[:, 1], diff[:, 2], dj, config.distance, (a1, a2), tau, beta_i, beta_j
    )
    # A row can bind only if some force within the box makes its left side exceed h. Its
    # largest value over the box is at most (g_i |w_i|_1 + g_j |w_j|_1) max|bound| (the
    # exact value, sum_k max(c_k lo_k, c_k hi_k), needs more work for little gain): rows
    # below that are dropped, a few that could not bind are kept (harmless).
    if np.isfinite(bound):
        reach = (gain[i] * np.abs(w_i).sum(axis=1) + gain[j] * np.abs(w_j).sum(axis=1)) * bound
        keep = np.flatnonzero(reach > rhs)
    else:  # an unbounded force can violate any row
        keep = np.arange(i.size)
    if keep.size == 0:
        return None
    ik, jk = i[keep], j[keep]
    # Sparse rows: each touches the 2 n forces of its two members.
    cols = np.concatenate([ik[:, None] * n + np.arange(n), jk[:, None] * n + np.arange(n)], axis=1)
    vals = np.concatenate([-gain[ik][:, None] * w_i[keep], gain[jk][:, None] * w_j[keep]], axis=1)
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
