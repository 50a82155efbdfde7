"""Barrier rows between members and fixed points (a failed robot, an obstacle).

**The point.** A fixed point ``p`` is a member that never moves and takes no force: with
``dx = x_i - p`` the pairwise barrier of :mod:`swarm_env.core.safety`, ``b = |dx|^2 - D^2``
and ``b'' + (alpha_1 + alpha_2) b' + alpha_1 alpha_2 b >= 0``, becomes one row in member
``i``'s force alone:

    -n . g_i u_i <= ( |v_i|^2 + dx . a0_i + (alpha_1 + alpha_2) dx . v_i
                      + alpha_1 alpha_2 (|dx|^2 - D^2) / 2 ) / |dx|,

``n = dx / |dx|``, with the same rates, the same safe set (``b' + alpha_1 b >= 0``) and the
same guarantee as a pair of members (:func:`obstacle_rows`).

**The lane.** A member sweeping towards a fixed point closes in at the swarm's speed
(5 m/s on the circle), not at the few m/s members close in on each other; the point's
barrier then asks for more braking than the tyres give, and a member held back heats and
stretches the whole swarm (``docs/robustness.md``). The swarm's motion is known ahead,
though: a member that keeps its offset to the reference center ``c(t)`` is, ``s`` seconds
later, at ``x_i + c(t + s) - c(t)``, and meets the point exactly when ``x_i`` lies on

    L(t) = { p - (c(t + s) - c(t)) : 0 <= s <= S },

the point's *lane* through the swarm. As a set, ``L`` moves with the reference center
(velocity ``c'(t)``, acceleration ``c''(t)``): a member that keeps off the lane keeps off
the point for the horizon ``S``, by steering off the lane while the point is still seconds
away, instead of braking when it is near. :func:`lane_rows` adds, per member and point, the
barrier above against the lane's nearest point, moving with the lane (only the motion
normal to the lane changes the distance to it), with slower rates (:data:`LANE_RATES`;
the approach to a lane is the members' own slow motion). Its half-width is
:func:`pass_distance` at the swarm's speed plus :data:`LANE_MARGIN`: the miss distance
from which the point's own barrier never asks a passing member to brake (1.88 m at
5 m/s), so the point's row, which stays as the guarantee, does not bind on a pass. The
lane is that wide up to :data:`LANE_FULL` s ahead and narrows to nothing at
:data:`LANE_HORIZON` s, so its far end never sweeps onto a member; it opens over
:data:`LANE_OPENING` s after the point appears (members then inside it are eased out).
On the paper's circle the lane is a bit over half the circle the center traces through
the point; the members part in front of the point and close behind it. A much wider
lane crowds the swarm: across its center it keeps every member ``w`` from it, so
``J >= M w^2 / 2`` (16.9 of the 20.8 m² at five members for ``w = 2.6`` m, where the
errors grow again); ``docs/robustness.md`` has the measurements.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from swarm_env.core.safety import SafetyConfig, held_barrier, hold_lead
from swarm_env.errors import InvalidValueError
from swarm_env.validation import finite_array

__all__ = [
    "LANE_FULL",
    "LANE_HORIZON",
    "LANE_MARGIN",
    "LANE_OPENING",
    "LANE_RATES",
    "CenterAhead",
    "lane_rows",
    "obstacle_rows",
    "pass_distance",
]

#: s: the lane is full width this far ahead of the point ...
LANE_FULL = 2.0
#: s: ... and narrows linearly to nothing at this horizon.
LANE_HORIZON = 3.5
#: m: the lane's half-width beyond :func:`pass_distance` at the swarm's speed.
LANE_MARGIN = 0.15
#: s: a lane opens (its width grows from zero) over this long.
LANE_OPENING = 2.0
#: (alpha_1, alpha_2), 1/s, of the lane's barrier rows.
LANE_RATES = (2.0, 2.0)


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
    *,
    hold: float = 0.0,
    jerk_free: np.ndarray | None = None,
    damping_rate: np.ndarray | None = None,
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
    hold, jerk_free, damping_rate
        The forces' hold, s, the members' jerks without control and their ``b / m``, as
        for :func:`~.safety.barrier_rows` (the points do not move).

    Returns
    -------
    (G, h) with ``G`` (r, M n) sparse (``n`` nonzeros a row; dense with ``dense``), or None
    when no row can bind.
    """
    m, n = x.shape
    pts = finite_array("obstacles", obstacles, (None, n))
    if pts.shape[0] == 0:
        return None
    i = np.repeat(np.arange(m), pts.shape[0])
    dx = x[i] - np.tile(pts, (m, 1))
    rates = (config.first_rate, config.rate)
    held = None
    tau = hold_lead(hold, config.rate)
    if tau > 0.0:
        if jerk_free is None or damping_rate is None:
            raise InvalidValueError("obstacle_rows with a hold needs jerk_free and damping_rate")
        held = (tau, jerk_free[i], damping_rate[i])
    args = (config.distance, rates, gain, lo, hi, m, dense, held)
    return _point_rows(i, dx, v[i], a_free[i], *args)


def lane_rows(
    x: np.ndarray,
    v: np.ndarray,
    a_free: np.ndarray,
    gain: np.ndarray,
    obstacles: np.ndarray,
    ahead: np.ndarray,
    times: np.ndarray,
    center_rate: np.ndarray,
    center_accel: np.ndarray,
    config: SafetyConfig,
    opening: float,
    lo: np.ndarray,
    hi: np.ndarray,
    dense: bool = False,
) -> tuple[sp.csr_matrix | np.ndarray, np.ndarray] | None:
    """Rows ``G u <= h`` keeping every member off every fixed point's lane (module
    docstring): one row per member and point, against the lane's nearest point.

    Parameters
    ----------
    x, v, a_free, gain, obstacles, config, lo, hi, dense
        As :func:`obstacle_rows`.
    ahead : (S, n) array, m
        ``c(t + s_j) - c(t)`` at the sample times ``times`` (:meth:`CenterAhead.offsets`).
    times : (S,) array, s
        ``s_j``, increasing from 0.
    center_rate, center_accel : (n,) arrays
        ``c'(t)`` and ``c''(t)``, the lane's velocity and acceleration.
    opening : float
        The fraction in [0, 1] of the lane's width in force: a lane opens over
        :data:`LANE_OPENING` s from the point's appearance (members in it are eased out).

    Returns
    -------
    As :func:`obstacle_rows`.
    """
    m, n = x.shape
    pts = finite_array("obstacles", obstacles, (None, n))
    ahead = finite_array("ahead", ahead, (None, n))
    s = np.asarray(times, dtype=float)
    if ahead.shape[0] != s.shape[0]:
        raise InvalidValueError(
            f"ahead has {ahead.shape[0]} samples and times {s.shape[0]}: they must match"
        )
    if pts.shape[0] == 0:
        return None
    speed = float(np.linalg.norm(center_rate))
    full = pass_distance(speed, config) + LANE_MARGIN
    width = (
        float(np.clip(opening, 0.0, 1.0))
        * full
        * np.clip((LANE_HORIZON - s) / (LANE_HORIZON - LANE_FULL), 0.0, 1.0)
    )
    lane = pts[:, None, :] - ahead[None, :, :]  # (k, S, n) lane samples of every point
    gap = x[:, None, None, :] - lane[None]  # (M, k, S, n)
    dist = np.sqrt(np.einsum("mksn,mksn->mks", gap, gap))
    j = np.argmin(dist - width, axis=2)  # (M, k) the nearest sample, by clearance
    i = np.repeat(np.arange(m), pts.shape[0])
    jk = j.ravel()
    kk = np.tile(np.arange(pts.shape[0]), m)
    dx = gap[i, kk, jk]
    wide = width[jk] > 0.0
    if not wide.any():
        return None
    i, dx, jk = i[wide], dx[wide], jk[wide]
    dv = v[i] - center_rate
    da = a_free[i] - center_accel
    return _point_rows(i, dx, dv, da, width[jk], LANE_RATES, gain, lo, hi, m, dense)


def pass_distance(speed: float, config: SafetyConfig) -> float:
    """The least distance, m, at which a member passing a fixed point in a straight line
    at ``speed`` m/s never makes the point's barrier (:func:`obstacle_rows`) ask for
    braking: along the pass, ``b'' + (a1 + a2) b' + a1 a2 b >= 0`` with no acceleration
    holds for every distance to go exactly when the miss distance is at least
    ``sqrt(D^2 + speed^2 (a1^2 + a2^2) / (a1 a2)^2)`` (1.88 m at 5 m/s with the robots'
    D = 0.6 m and rates 8 and 3 1/s)."""
    a1, a2 = config.first_rate, config.rate
    return math.sqrt(config.distance**2 + speed**2 * (a1 * a1 + a2 * a2) / (a1 * a2) ** 2)


def _point_rows(i, dx, dv, da, distance, rates, gain, lo, hi, m, dense, held=None):
    """Barrier rows of members ``i`` against points at ``-dx`` moving at ``v_i - dv`` with
    acceleration ``a0_i - da`` (module docstring), rows no force in the box can violate
    dropped. ``held``: ``(tau, dj, beta)``, the lead of :func:`~.safety.hold_lead`, the
    members' jerks without control relative to the points' and their damping rates."""
    n = dx.shape[1]
    tau, dj, beta = (0.0, None, 0.0) if held is None else held
    rhs, w, _ = held_barrier(dx, dv, da, dj, distance, rates, tau, beta)
    # a row can bind only if some force in the box makes its left side exceed h
    bound = np.maximum(np.abs(lo), np.abs(hi)).reshape(m, n).max(axis=1)[i]
    reach = gain[i] * np.abs(w).sum(axis=1) * bound
    keep = np.flatnonzero(~np.isfinite(reach) | (reach > rhs))
    if keep.size == 0:
        return None
    ik = i[keep]
    cols = ik[:, None] * n + np.arange(n)
    vals = -gain[ik][:, None] * w[keep]
    if dense:
        G = np.zeros((keep.size, m * n))
        G[np.arange(keep.size)[:, None], cols] = vals
        return G, rhs[keep]
    indptr = np.arange(keep.size + 1) * n
    return sp.csr_matrix((vals.ravel(), cols.ravel(), indptr), shape=(keep.size, m * n)), rhs[keep]


class CenterAhead:
    """The reference center's path ahead, ``c(t + s_j) - c(t)`` at ``s_j = j * spacing``
    up to :data:`LANE_HORIZON`, from samples of the center on the grid ``k * spacing`` (a
    rollout's control ticks) kept between calls: along a rollout the center signal is
    asked for each sample once.

    Parameters
    ----------
    signal : callable
        ``signal(t) -> (value, rate, accel)``, the reference's center.
    spacing : float, s
        The control period.
    """

    def __init__(self, signal: Callable, spacing: float) -> None:
        self.signal = signal
        self.spacing = float(spacing)
        self.count = math.floor(LANE_HORIZON / self.spacing + 1e-9) + 1
        #: (S,) the sample times ``s_j``, s
        self.times = np.arange(self.count) * self.spacing
        self._start = 0
        self._samples = np.zeros((0, 1))

    def offsets(self, t: float) -> np.ndarray:
        """``(S, n)``: ``c(t + s_j) - c(t)`` (``t`` rounded to the grid for the samples)."""
        k0 = round(t / self.spacing)
        start, have = self._start, self._samples.shape[0]
        if not (start <= k0 and k0 + self.count <= start + have):
            old = dict(zip(range(start, start + have), self._samples, strict=True))
            ks = range(k0, k0 + 2 * self.count)
            self._samples = np.array([old[k] if k in old else self._at(k) for k in ks])
            self._start = start = k0
        window = self._samples[k0 - start : k0 - start + self.count]
        return window - np.asarray(self.signal(t)[0], dtype=float)

    def _at(self, k: int) -> np.ndarray:
        return np.asarray(self.signal(k * self.spacing)[0], dtype=float)
