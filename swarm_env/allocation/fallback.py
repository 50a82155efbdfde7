"""The allocation's answer when ``B u = nu`` cannot hold: bounded, prioritised least squares.

Without inequality rows this is QCAT's ``wls_alloc`` (Haerkegaard):

    min 1/2 [ (B u - nu)' V (B u - nu) + u' W u ]  s.t.  lo <= u <= hi,

``V = gamma * diag(priorities)**2``, solved by :func:`wls_active_set`.  With inequality
rows ``G u <= h`` (e.g. collision barriers) :func:`relaxed_rows_solve` keeps the rows and
the highest-priority equality rows exact where the box allows it, and meets the other
rows in weighted least squares: "safety and the top-priority rows win"; where the box
cannot meet the rows, their largest excess is the least possible and the others hold.
(Without rows :func:`~.dual.relaxed_solve` holds the center exact first;
:func:`wls_active_set` is the answer when it cannot.)
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from swarm_env.allocation.active_set import block, ratio_test, worst_multiplier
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
    *,
    exact: bool = False,
    row_priorities: np.ndarray | None = None,
) -> tuple[np.ndarray, int, bool]:
    """The relaxed allocation with hard rows ``G u <= h``, in the stated order.

    The rows first, then the top-priority rows of ``B`` (the center), then the others in
    least squares (weights :func:`~.dual.lexicographic_weights`), then the effort: one
    elastic QP (:func:`~.elastic.elastic_solve`, an interior-point method) with the rows
    and the center as exact penalties, which hold exactly where the box allows; where
    the rows cannot hold, the largest excess of a row is the least possible, then their
    sum. When the center cannot hold either, every row of ``B`` is met in weighted least
    squares (the center 100 times heavier than T and J by default), the rows still
    first: a second solve. The answer holds the rows to the interior-point method's
    accuracy (1e-9).

    ``exact``: every row of ``B u = nu`` an exact penalty too, so that the answer meets
    ``B u = nu`` whenever the rows allow (one solve).

    ``row_priorities`` (one per row; larger gives way later): where the box cannot meet
    the rows and a row above the lowest priority gave way, the rows are relaxed level by
    level instead (:func:`_ranked_solve`): a row of a higher level gives way only by what
    the box cannot spare it whatever the rows below do. (When no row above the lowest
    level gives way in the one solve, that answer is already the ranked one: it meets
    every higher row, and no answer that meets them has a smaller excess below.)

    Returns
    -------
    (u, iterations, converged)
    """
    sol, iters = _relaxed(B, nu, w, priorities, lo, hi, G, h, tol, exact)
    if exact or row_priorities is None or sol.row_excess.size == 0:
        return sol.u, iters, sol.converged
    levels = np.unique(row_priorities)[::-1]  # the highest first
    row_tol = TOLERANCES.row_tolerance(h)
    if levels.size > 1 and np.any(sol.row_excess[row_priorities > levels[-1]] > row_tol):
        ranked = _ranked_solve(B, nu, w, priorities, lo, hi, G, h, tol, row_priorities, levels)
        u, it, converged = ranked
        iters += it
        if u is not None:
            excess = np.maximum(G @ u - h, 0.0)
            if _ranked_better(excess, sol.row_excess, row_priorities, levels, row_tol):
                return u, iters, converged
    return sol.u, iters, sol.converged


def _ranked_better(excess, other, row_priorities, levels, row_tol) -> bool:
    """Whether rows giving way by ``excess`` beat ``other`` level by level (the largest
    excess of the highest level first; equal within ``row_tol``: the next level)."""
    for level in levels:
        at = row_priorities == level
        a, b = float(excess[at].max()), float(other[at].max())
        if a < b - row_tol:
            return True
        if a > b + row_tol:
            return False
    return False


def _relaxed(B, nu, w, priorities, lo, hi, G, h, tol, exact, hard=None):
    """One level of :func:`relaxed_rows_solve`: ``(solution, iterations)``, the second
    solve (every row of ``B`` in weighted least squares) when the center cannot hold."""
    top = priorities >= priorities.max()
    sol = elastic_solve(B, nu, w, priorities, lo, hi, G, h, tol=tol, exact=exact, hard=hard)
    iters = sol.iterations
    if not exact and not top.all() and not sol.top_exact:
        # the center out of reach too: every row of B in weighted least squares, the
        # center 100 times heavier than T and J (the priorities squared), under the rows
        sol = elastic_solve(B, nu, w, priorities, lo, hi, G, h, tol=tol, top_exact=False, hard=hard)
        iters += sol.iterations
    return sol, iters


def _ranked_solve(B, nu, w, priorities, lo, hi, G, h, tol, row_priorities, levels):
    """The rows relaxed level by level, the highest first (preemptive goal programming):
    each level's rows are the elastic rows of one solve in which the levels above are
    hard, each row at the excess it gave way by in its own level's solve plus the row
    tolerance (:func:`~.elastic.elastic_solve`'s ``hard`` rows: a row that held keeps
    holding, one that gave way gives way no further), and the levels below are left
    out; the last solve, with the lowest level elastic, is the answer. Returns ``(u,
    iterations, converged)``, ``converged`` the last solve's; ``u`` is None when a middle
    level's answer broke the rows held above it (the rows held below would then have
    no common point). The caller compares ``u`` with the one-level answer level by
    level (hard rows without an interior can stop the interior-point method short).
    ``levels``: the distinct priorities, the highest first."""
    G = sp.csr_matrix(G) if sp.issparse(G) else np.asarray(G)
    margin = TOLERANCES.row_tolerance(h)
    held_G, held_h = [], []
    iters = 0
    for n, level in enumerate(levels):
        rows = np.flatnonzero(row_priorities == level)
        Gl, hl = G[rows], h[rows]
        held = None
        if held_G:
            stack = sp.vstack(held_G, format="csr") if sp.issparse(G) else np.vstack(held_G)
            held = (stack, np.concatenate(held_h))
        sol, it = _relaxed(B, nu, w, priorities, lo, hi, Gl, hl, tol, False, held)
        iters += it
        last = n == levels.size - 1
        if held is not None and not last and np.any(held[0] @ sol.u - held[1] > margin):
            return None, iters, False
        held_G.append(Gl)
        held_h.append(hl + sol.row_excess + margin)
    return sol.u, iters, sol.converged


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
