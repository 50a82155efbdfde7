"""Exact primal active-set solution of the allocation QP, with bounds and inequality rows.

``min 1/2 u' W u  s.t.  E u = e,  lo <= u <= hi,  G u <= h``  with ``W`` diagonal.

* :func:`working_set_solution` solves the problem on a guessed working set (bounds held
  at their values, rows held as equalities) and accepts the answer only when the KKT
  conditions hold: primal feasibility and multipliers of the right sign.  With the
  previous call's working set this is the allocator's warm path: one small linear solve.
* :func:`active_set` is the primal active-set method from a feasible point; exact (no
  tolerance beyond rounding), which is what ADMM lacks near the feasibility boundary.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from swarm_env.allocation.checks import dense
from swarm_env.allocation.pinv import pinv_solve, svd_tall, within
from swarm_env.allocation.problem import TOLERANCES
from swarm_env.allocation.result import PINV_RCOND

__all__ = ["active_set", "retarget", "working_set_solution"]

_posv = lapack.dposv


def working_set_solution(
    B: np.ndarray,
    nu: np.ndarray,
    w: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    at_lo: np.ndarray,
    at_hi: np.ndarray,
    tol: float,
    G: np.ndarray | None = None,
    h: np.ndarray | None = None,
    rows: np.ndarray | None = None,
) -> tuple[np.ndarray, float] | None:
    """The QP optimum and its residual if ``(at_lo, at_hi, rows)`` is its active set.

    The working set's equality problem is solved through its normal equations
    (Cholesky).  The answer is accepted only when it satisfies the KKT conditions: free
    inputs within their bounds, ``B u = nu`` within ``tol``, rows satisfied (held rows
    with equality), and every held bound and row pushed against by the objective
    (multipliers of the right sign).  A working set that is rank deficient or wrong
    returns None; the caller then uses a slower exact path.  (The residual check also
    guards against an ill-conditioned solve.)

    Parameters
    ----------
    B, nu : (m, k), (m,) arrays
        Equality rows ``B u = nu``.
    w : (k,) array
        ``W`` diagonal.
    lo, hi : (k,) arrays
        Bounds.
    at_lo, at_hi : (k,) bool arrays
        Bounds held at their values.
    tol : float
        Absolute tolerance on ``max|B u - nu|``.
    G, h : (r, k), (r,) arrays, optional
        Inequality rows ``G u <= h`` (unit-norm rows).
    rows : (r,) bool array, optional
        Rows held as equalities.
    """
    fixed = at_lo | at_hi
    free_idx = np.flatnonzero(~fixed)
    fixed_idx = np.flatnonzero(fixed)
    held = rows is not None and bool(rows.any())
    if held:
        C = np.vstack([B, dense(G[rows])])
        d = np.concatenate([nu, h[rows]])
    else:
        C, d = B, nu
    if free_idx.size < C.shape[0]:
        return None
    u_fix = np.where(at_lo[fixed_idx], lo[fixed_idx], hi[fixed_idx])
    C_fix = C[:, fixed_idx]
    d = d - C_fix @ u_fix
    Cf = C[:, free_idx]
    CD = Cf / w[free_idx]
    _, y, info = _posv(CD @ Cf.T, d)
    if info != 0:
        return None
    uf = CD.T @ y
    uc = np.minimum(np.maximum(uf, lo[free_idx]), hi[free_idx])
    if not np.abs(uc - uf).max() <= 1e-12 * (1.0 + np.abs(uf).max()):
        return None  # a free input outside its bounds (also catches NaN)
    u = np.empty(B.shape[1])
    u[free_idx] = uc
    u[fixed_idx] = u_fix
    res = float(np.abs(B @ u - nu).max())
    if not res <= tol:
        return None
    if fixed_idx.size:
        # > 0 pushes u up: a bound held high must be pushed up, one held low down
        g = C_fix.T @ y - w[fixed_idx] * u_fix
        g[at_hi[fixed_idx]] *= -1.0
        if g.max() > 1e-9 * (1.0 + np.abs(w[fixed_idx] * u_fix).max()):
            return None
    if G is not None:
        gu = G @ u
        row_tol = TOLERANCES.row_tolerance(h)
        if (gu - h).max() > row_tol:
            return None
        if held:
            if np.abs(gu[rows] - h[rows]).max() > row_tol:
                return None
            mu_tol = 1e-9 * (1.0 + np.abs(w * u).max())
            if y[B.shape[0] :].max() > mu_tol:  # row multipliers mu = -y >= 0
                return None
    return u, res


def _null_step(Cf: np.ndarray, dsqrt: np.ndarray, uf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Best step ``p`` with ``Cf p = 0`` for ``min 1/2 (uf + p)' D^-1 (uf + p)``.

    Working in the null space (rather than re-solving ``Cf x = rhs``) keeps rounding out
    of the direction: with as many free inputs as rows the step is exactly zero, so a
    rounding-sized step can never add a bound that breaks linear independence.

    Returns
    -------
    p : numpy.ndarray, shape (f,)
    lam : numpy.ndarray, shape (r,)
        Multipliers at ``uf + p`` (minimum norm): ``uf + p = D Cf' lam``.
    """
    r = Cf.shape[0]
    if Cf.shape[1] == 0:
        return np.zeros(0), np.zeros(r)
    z = uf / dsqrt
    U, s, Vt = svd_tall(Cf * dsqrt)
    if s.size == 0 or s[0] <= 0.0:  # pragma: no cover - degenerate
        return -uf, np.zeros(r)
    q = int(np.count_nonzero(s > PINV_RCOND * s[0]))
    c = U[:, :q].T @ z
    p = dsqrt * (U[:, :q] @ c - z)
    return p, Vt[:q].T @ (c / s[:q])


def _initial_working_set(
    Bs: np.ndarray, u: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Working set = bounds active at ``u``, minus a few so the free columns keep rank.

    The primal active-set method needs linearly independent working constraints, i.e.
    the free columns of ``Bs = B W^-1/2`` must span what all columns span.  Columns are
    freed greedily (largest component outside the current span), at most ``m`` of them.
    """
    rcond = PINV_RCOND
    at_lo = u <= lo
    at_hi = (u >= hi) & ~at_lo
    free = ~(at_lo | at_hi)
    s_all = np.linalg.svd(Bs, compute_uv=False)
    if s_all.size == 0 or s_all[0] <= 0.0:
        return at_lo, at_hi
    target_rank = int(np.count_nonzero(s_all > rcond * s_all[0]))
    Uf, sf, _ = np.linalg.svd(Bs[:, free], full_matrices=False)
    Q = Uf[:, sf > rcond * s_all[0]] if sf.size else np.zeros((Bs.shape[0], 0))
    while Q.shape[1] < target_rank:
        cand = np.flatnonzero(~free)
        R = Bs[:, cand] - Q @ (Q.T @ Bs[:, cand])
        norms = np.sqrt(np.einsum("ij,ij->j", R, R))
        i = int(np.argmax(norms))
        if norms[i] <= rcond * s_all[0]:
            break
        j = int(cand[i])
        free[j], at_lo[j], at_hi[j] = True, False, False
        Q = np.column_stack([Q, R[:, i] / norms[i]])
    return at_lo, at_hi


def ratio_test(
    uf: np.ndarray, p: np.ndarray, lof: np.ndarray, hif: np.ndarray, bland: bool
) -> tuple[int, float]:
    """Longest step ``alpha <= 1`` along ``p`` within the bounds, and the blocking index."""
    steps = np.full(p.shape, np.inf)
    up, down = p > 0, p < 0
    steps[up] = (hif[up] - uf[up]) / p[up]
    steps[down] = (lof[down] - uf[down]) / p[down]
    np.maximum(steps, 0.0, out=steps)
    smin = float(steps.min(initial=np.inf))
    if bland:  # least index among (near-)ties
        jloc = int(np.flatnonzero(steps <= smin * (1 + 1e-12) + 1e-300)[0])
    else:
        jloc = int(np.argmin(steps))
    return jloc, min(1.0, smin)


def block(
    j: int,
    upper: bool,
    u: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    at_lo: np.ndarray,
    at_hi: np.ndarray,
) -> None:
    """Add bound ``j`` to the working set and put ``u_j`` exactly on it."""
    if upper:
        at_hi[j], u[j] = True, hi[j]
    else:
        at_lo[j], u[j] = True, lo[j]


def worst_multiplier(
    g: np.ndarray, at_lo: np.ndarray, at_hi: np.ndarray, tol: float, bland: bool
) -> int:
    """Working-set bound with a wrong-sign multiplier (-1 if none).

    ``g`` is minus the objective gradient plus the equality terms: a bound ``u_j <= hi``
    is correctly active when ``g_j >= 0`` and ``u_j >= lo`` when ``g_j <= 0``.
    """
    mu = np.full(g.shape, np.inf)
    mu[at_hi] = g[at_hi]
    mu[at_lo] = -g[at_lo]
    negative = np.flatnonzero(mu < -tol)
    if negative.size == 0:
        return -1
    return int(negative[0]) if bland else int(np.argmin(mu))


def active_set(
    E: np.ndarray,
    w: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    u0: np.ndarray,
    max_iter: int,
    G: np.ndarray | None = None,
    h: np.ndarray | None = None,
) -> tuple[np.ndarray, bool, int, np.ndarray, np.ndarray, np.ndarray]:
    """Primal active set for ``min 1/2 u'Wu s.t. E u = E u0, lo <= u <= hi, G u <= h``.

    ``u0`` must lie in the box and satisfy the rows; all steps lie in the null space of
    ``E`` and of the rows in the working set, so the iterates keep ``E u = E u0`` and stay
    feasible.  The initial working set is the set of bounds active at ``u0`` reduced to
    linearly independent constraints; rows join the working set when a step reaches
    them.  After a run of degenerate (zero-length) steps it switches to least-index
    (Bland) choices to avoid cycling, and a long run stops it (not converged; ``u`` is
    still feasible).

    Returns
    -------
    u : numpy.ndarray, shape (k,)
    converged : bool
        True when the KKT conditions hold.
    iterations : int
    at_lo, at_hi : numpy.ndarray of bool, shape (k,)
        Final working set of bounds.
    rows : numpy.ndarray of bool, shape (r,)
        Final working set of rows (empty without rows).
    """
    dsqrt = 1.0 / np.sqrt(w)
    u = u0.copy()
    at_lo, at_hi = _initial_working_set(E * dsqrt, u, lo, hi)
    r = 0 if G is None else G.shape[0]
    rows = np.zeros(r, dtype=bool)
    scale = max(1.0, float(np.max(np.abs(u))))
    m = E.shape[0]
    degenerate = 0
    for it in range(1, max_iter + 1):
        bland = degenerate > 10
        if degenerate > 4 * (m + r) + 20:
            # Stuck at a degenerate vertex (no working set with valid multipliers was
            # found among the recent ones): u is feasible and (numerically) stationary.
            return u, False, it, at_lo, at_hi, rows
        free = ~(at_lo | at_hi)
        C = E if not rows.any() else np.vstack([E, G[rows]])
        p, lam = _null_step(C[:, free], dsqrt[free], u[free])
        moved = np.max(np.abs(p), initial=0.0) > 1e-13 * scale
        if moved:
            jloc, alpha = ratio_test(u[free], p, lo[free], hi[free], bland)
            row_hit = -1
            if r:
                gp = G[:, free] @ p
                cand = (~rows) & (gp > 1e-14 * scale)
                if cand.any():
                    steps = np.full(r, np.inf)
                    steps[cand] = np.maximum(h[cand] - G[cand] @ u, 0.0) / gp[cand]
                    jr = int(np.argmin(steps))
                    if steps[jr] < alpha:
                        alpha, row_hit = float(steps[jr]), jr
            u[free] += alpha * p
            degenerate = degenerate + 1 if alpha * np.max(np.abs(p)) <= 1e-13 * scale else 0
            if row_hit >= 0:
                rows[row_hit] = True
                continue
            if alpha < 1.0:
                block(np.flatnonzero(free)[jloc], p[jloc] > 0, u, lo, hi, at_lo, at_hi)
                continue
        # At the working-set optimum (lam belongs to it): check the multipliers.
        g = C.T @ lam - w * u  # > 0 pushes u up: must be held by an upper bound
        mu_tol = 1e-10 * max(1.0, float(np.max(np.abs(w * u))))
        j = worst_multiplier(g, at_lo, at_hi, mu_tol, bland)
        if rows.any():
            idx = np.flatnonzero(rows)
            y_rows = lam[m:]  # mu = -y >= 0 for a row held as G_j u = h_j
            bad = y_rows > mu_tol
            if bad.any():
                jr = int(idx[np.flatnonzero(bad)[0]]) if bland else int(idx[np.argmax(y_rows)])
                worse_than_bound = (
                    j < 0 or bland or float(np.max(y_rows)) > (-g[j] if at_hi[j] else g[j])
                )
                if worse_than_bound:
                    rows[jr] = False
                    degenerate += 0 if moved else 1
                    continue
        if j < 0:
            return u, True, it, at_lo, at_hi, rows
        at_lo[j] = at_hi[j] = False
        degenerate += 0 if moved else 1
    return u, False, max_iter, at_lo, at_hi, rows


def retarget(
    B: np.ndarray,
    nu: np.ndarray,
    w: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    u: np.ndarray,
    at_lo: np.ndarray,
    at_hi: np.ndarray,
) -> np.ndarray | None:
    """Re-solve the working-set subproblem for the true ``nu``; None if it leaves the box."""
    free = ~(at_lo | at_hi)
    rhs = nu - B[:, ~free] @ u[~free]
    cand = u.copy()
    if free.any():
        cand[free], _ = pinv_solve(B[:, free], rhs, 1.0 / np.sqrt(w[free]), PINV_RCOND)
    return cand if within(cand, lo, hi) else None
