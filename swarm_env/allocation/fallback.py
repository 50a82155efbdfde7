"""The allocation's answer when ``B u = nu`` cannot hold: bounded, prioritised least squares.

Without inequality rows this is QCAT's ``wls_alloc`` (Haerkegaard):

    min 1/2 [ (B u - nu)' V (B u - nu) + u' W u ]  s.t.  lo <= u <= hi,

``V = gamma * diag(priorities)**2``, solved by :func:`wls_active_set`.  With inequality
rows ``G u <= h`` (e.g. collision barriers) :func:`relaxed_rows_solve` keeps the rows hard
and the highest-priority equality rows exact when the box allows it, and meets the other
rows in weighted least squares: "safety and the top-priority rows win"; rows the box
cannot meet give way by the least possible.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from swarm_env.allocation.active_set import active_set, block, ratio_test, worst_multiplier
from swarm_env.allocation.dual import lexicographic_weights, relaxed_rows_dual
from swarm_env.allocation.elastic import elastic_solve
from swarm_env.allocation.pinv import residual
from swarm_env.allocation.problem import TOLERANCES
from swarm_env.allocation.result import AllocationResult

__all__ = ["relaxed_result", "relaxed_rows_solve", "wls_active_set"]


def wls_active_set(
    B: np.ndarray,
    nu: np.ndarray,
    w: np.ndarray,
    v: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    u0: np.ndarray,
    max_iter: int,
) -> tuple[np.ndarray, bool, int]:
    """Bounded weighted least squares (QCAT ``wls_alloc``), exact primal active set.

    ``min 1/2 [ (B u - nu)' V (B u - nu) + u' W u ]  s.t.  lo <= u <= hi`` with
    ``V = diag(v)`` (``v = gamma * priorities**2``) and ``W = diag(w)``.  The Hessian
    ``W + B' V B`` is diagonal plus rank ``m``, so each working-set subproblem is solved
    through the Woodbury identity with one ``m x m`` system; strictly convex, hence no
    cycling.  Starts from ``u0`` clipped, with the bounds active there as working set
    (warm start from the previous call's answer).

    Returns
    -------
    u : numpy.ndarray, shape (k,)
        Within the bounds.
    converged : bool
    iterations : int
    """
    u = np.clip(u0, lo, hi)
    at_lo = u <= lo
    at_hi = (u >= hi) & ~at_lo
    vinv = np.diag(1.0 / v)
    for it in range(1, max_iter + 1):
        free = ~(at_lo | at_hi)
        if free.any():
            Bf = B[:, free]
            d = 1.0 / w[free]
            # Working-set minimiser, by push-through/Woodbury:
            # (W_F + B_F'VB_F)^-1 B_F'V rho = D B_F' (V^-1 + B_F D B_F')^-1 rho.
            # Solving for u_F itself (not for a Newton step from the gradient) avoids
            # cancelling gamma-sized terms.
            rho = nu - B[:, ~free] @ u[~free]
            lam = np.linalg.solve(vinv + (Bf * d) @ Bf.T, rho)
            p = d * (Bf.T @ lam) - u[free]
            jloc, alpha = ratio_test(u[free], p, lo[free], hi[free], False)
            u[free] += alpha * p
            if alpha < 1.0:
                block(np.flatnonzero(free)[jloc], p[jloc] > 0, u, lo, hi, at_lo, at_hi)
                continue
        pull = B.T @ (v * (B @ u - nu))
        g = w * u + pull  # objective gradient
        # multipliers on the effort's scale (the pull is gamma-sized where a bound holds
        # a row back; on its scale a wrong working set could pass), plus its rounding
        gtol = 1e-9 * float(np.max(np.abs(w * u))) + 1e-13 * float(np.max(np.abs(pull)))
        j = worst_multiplier(-g, at_lo, at_hi, gtol, False)
        if j < 0:
            return u, True, it
        at_lo[j] = at_hi[j] = False
    return u, False, max_iter


def _augmented(
    B: np.ndarray,
    nu: np.ndarray,
    w: np.ndarray,
    v: np.ndarray,
    hard: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    G: np.ndarray,
    h: np.ndarray,
    u0: np.ndarray,
) -> tuple[np.ndarray, bool, int]:
    """``min 1/2 [u'Wu + r'V r]`` s.t. ``B_hard u = nu_hard``, ``B_soft u - r = nu_soft``,
    box, ``G u <= h``, by the active-set method on ``x = (u, r)`` from ``u0``.

    The residuals ``r`` of the soft rows are free variables with weights ``v``, so the
    Hessian stays diagonal and the same exact active-set method applies.
    """
    m, k = B.shape
    soft = ~hard
    s = int(soft.sum())
    E = np.zeros((m, k + s))
    E[:, :k] = np.vstack([B[hard], B[soft]])
    E[np.count_nonzero(hard) :, k:] = -np.eye(s)
    x0 = np.concatenate([u0, B[soft] @ u0 - nu[soft]])
    wx = np.concatenate([w, v[soft]])
    lox = np.concatenate([lo, np.full(s, -np.inf)])
    hix = np.concatenate([hi, np.full(s, np.inf)])
    Gx = np.hstack([G, np.zeros((G.shape[0], s))])
    limit = TOLERANCES.iteration_limit(k + m)
    x, converged, it, *_ = active_set(E, wx, lox, hix, x0, limit, Gx, h)
    return np.clip(x[:k], lo, hi), converged, it


def relaxed_rows_solve(
    B: np.ndarray,
    nu: np.ndarray,
    w: np.ndarray,
    priorities: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    G,
    h: np.ndarray,
    tol: float,
    y_b: np.ndarray | None = None,
    *,
    dual: bool = True,
    exact: bool = False,
) -> tuple[np.ndarray, int, bool]:
    """The relaxed allocation with hard rows ``G u <= h``, in the stated order.

    The rows first, then the top-priority rows of ``B`` (the center), then the others in
    least squares (weights :func:`~.dual.lexicographic_weights`), then the effort:

    1. (``dual``, dense rows) the center and the rows hard, temperature and potential
       soft, by the dual (:func:`~.dual.relaxed_rows_dual`): a few Newton steps when it
       settles;
    2. otherwise one elastic QP (:func:`~.elastic.elastic_solve`, an interior-point
       method) with the rows and the center as exact penalties: they hold exactly where
       the box allows, and where it does not the largest excess of a row is the least
       possible, then their sum.
    When the center cannot hold either, every row of ``B`` is met in weighted least squares
    (the center 100 times heavier than T and J by default), the rows still first. With
    dense rows (a small swarm) the answer is polished by the exact active-set method on
    the structure found (the rows relaxed by their excess), so that the rows hold to
    rounding.

    ``exact`` (sparse rows): every row of ``B u = nu`` an exact penalty too, so that the
    answer meets ``B u = nu`` whenever the rows allow (:func:`~.elastic.elastic_solve`).

    Returns
    -------
    (u, iterations, converged)
    """
    top = priorities >= priorities.max()
    weights = lexicographic_weights(B, w, priorities)
    iters = 0
    dense = not sp.issparse(G)
    if dual and dense:  # sparse rows (a large swarm): the dual's Newton systems grow with
        # the rows it holds, the interior-point method's factorisations stay sparse
        found = relaxed_rows_dual(B, nu, w, priorities, lo, hi, G, h, tol, y_b)
        if found is not None and found[0] is not None:
            if not dense:
                return found[0], found[2], True
            u, ok, it = _augmented(B, nu, w, weights, top, lo, hi, G, h, found[0])
            return (u if ok else found[0]), found[2] + it, True
        if found is not None:
            iters = found[2]
    sol = elastic_solve(B, nu, w, priorities, lo, hi, G, h, tol=tol, exact=exact)
    iters += sol.iterations
    hard = top
    if not exact and not top.all() and not sol.top_exact:
        # the center out of reach too: every row of B in weighted least squares, the
        # center 100 times heavier than T and J (the priorities squared), under the rows
        sol = elastic_solve(B, nu, w, priorities, lo, hi, G, h, tol=tol, top_exact=False)
        iters += sol.iterations
        hard = np.zeros_like(top)
    if not dense or top.all():
        return sol.u, iters, sol.converged
    # the exact optimum on the structure found: the rows relaxed by their excess
    u, ok, it = _augmented(B, nu, w, weights, hard, lo, hi, G, h + sol.row_excess, sol.u)
    return (u if ok else sol.u), iters + it, sol.converged or ok


def relaxed_result(B, nu, u, tol, iters, rows, box_ok) -> AllocationResult:
    """A relaxed answer: ``"overridden"`` if the box alone allowed B u = nu, else not."""
    r = residual(B, u, nu)
    viol = row_tol = 0.0
    if rows is not None:
        viol = max(0.0, float(np.max(rows[0] @ u - rows[1])))
        row_tol = TOLERANCES.row_tolerance(rows[1])
    status = "overridden" if (rows is not None and box_ok) else "infeasible"
    ok = r <= tol and viol <= row_tol
    if ok:  # the solvers disagree: do not claim a conflict
        status = "solver_inaccurate"
    return AllocationResult(u, status, r, iters, "wls", ok, viol, shortfall=B @ u - nu)
