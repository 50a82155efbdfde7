"""The allocation's answer when ``B u = nu`` cannot hold: bounded, prioritised least squares.

Without inequality rows this is QCAT's ``wls_alloc`` (Haerkegaard):

    min 1/2 [ (B u - nu)' V (B u - nu) + u' W u ]  s.t.  lo <= u <= hi,

``V = gamma * diag(priorities)**2``, solved by :func:`wls_active_set`.  With inequality
rows ``G u <= h`` (e.g. collision barriers) :func:`prioritised_solve` keeps the rows hard
and the highest-priority equality rows exact when the box allows it, and meets the other
rows in weighted least squares: "safety and the top-priority rows win".
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp

from swarm_env.allocation.active_set import active_set, block, ratio_test, worst_multiplier
from swarm_env.allocation.dual import lexicographic_weights, relaxed_rows_dual
from swarm_env.allocation.lp import least_violation, min_residual_lp
from swarm_env.allocation.osqp_problem import OSQP_INF, PRIMAL_INFEASIBLE, SOLVED
from swarm_env.allocation.pinv import residual
from swarm_env.allocation.problem import TOLERANCES
from swarm_env.allocation.result import AllocationResult

_ACCEPTED = (
    SOLVED,
    osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
    osqp.SolverStatus.OSQP_MAX_ITER_REACHED,
)

__all__ = ["prioritised_solve", "relaxed_result", "relaxed_rows_solve", "wls_active_set"]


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


def prioritised_solve(
    B: np.ndarray,
    nu: np.ndarray,
    w: np.ndarray,
    v: np.ndarray,
    priorities: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    G: np.ndarray,
    h: np.ndarray,
    tol: float,
    row_tol: float,
) -> tuple[np.ndarray, int, float] | None:
    """Best bounded answer when ``B u = nu`` conflicts with the box or the rows.

    1. The rows are made satisfiable: if no ``u`` in the box meets every row, they are
       relaxed by the least uniform amount ``t`` that allows it (an LP).
    2. The rows with the highest priority are kept exact if the box and the rows allow
       it (an LP decides); the others are met in weighted least squares.
    3. Otherwise every row of ``B u = nu`` is met in weighted least squares.
    The rows (relaxed by ``t``) and the box always hold.

    Returns
    -------
    (u, iterations, converged), or None when HiGHS failed; ``converged`` is the
    active-set method's own flag (False: the iteration limit was hit).
    """
    iters = 0
    lv = least_violation(G, h, lo, hi)
    if lv is None:
        return None
    t, u_rows, nit = lv
    iters += nit
    h_eff = h + t if t > row_tol else h
    top = priorities >= priorities.max()
    if not top.all():
        lp = min_residual_lp(B[top], nu[top], lo, hi, G, h_eff)
        if lp is not None:
            iters += lp[2]
            if lp[0] <= tol:
                u, converged, it = _augmented(B, nu, w, v, top, lo, hi, G, h_eff, lp[1])
                return u, iters + it, converged
    none = np.zeros(B.shape[0], dtype=bool)
    u, converged, it = _augmented(B, nu, w, v, none, lo, hi, G, h_eff, u_rows)
    return u, iters + it, converged


def relaxed_rows_solve(
    B: np.ndarray,
    nu: np.ndarray,
    w: np.ndarray,
    v: np.ndarray,
    priorities: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    G: np.ndarray,
    h: np.ndarray,
    tol: float | None = None,
    y_b: np.ndarray | None = None,
) -> tuple[np.ndarray, int] | None:
    """The relaxed allocation with hard rows ``G u <= h`` by OSQP, in the stated order.

    ``min 1/2 [u' W u + s' V s]`` s.t. ``B_soft u - s = nu_soft``, ``B_hard u = nu_hard``,
    (``V``: :data:`~.dual.LEXICOGRAPHIC_WEIGHT` times the priorities squared, relative),
    box, ``G u <= h``: first with the highest-priority rows hard (by default the center
    exact, temperature and potential in least squares), and if that is infeasible with every
    row of ``B u = nu`` soft; if even the box and the rows alone are infeasible, the rows
    get slacks ``t >= 0`` 10^6 times heavier than any row of ``B u = nu`` (they give way
    by the least the box allows). One sparse QP a try, set up per call (the rows change
    every call); the objective is divided by ``max(v)`` and the answer polished. With
    ``tol`` (the tolerance on ``B u = nu``), the first try by the dual first
    (:func:`~.dual.relaxed_rows_dual`); OSQP solves the others.

    Returns
    -------
    (u, iterations), or None when OSQP found no finite answer. An inaccurate or
    iteration-capped answer is returned: the caller measures its residual and rows.
    """
    top = priorities >= priorities.max()
    tries = [(top, False), (np.zeros_like(top), False), (np.zeros_like(top), True)]
    iters = 0
    if tol is not None:
        found = relaxed_rows_dual(B, nu, w, priorities, lo, hi, G, h, tol, y_b)
        if found is not None and found[0] is not None:
            if sp.issparse(G):
                return found[0], found[2]
            # dense (a small swarm): the exact active-set answer from the dual's, whose
            # rows then hold to rounding rather than to the dual's tolerance
            u, ok, it = _augmented(B, nu, w, lexicographic_weights(B, w), top, lo, hi, G, h,
                                   found[0])  # fmt: skip
            return (u if ok else found[0]), found[2] + it
        if found is not None:  # the first try proved infeasible by the dual
            iters, tries = found[2], tries[1:]
    for hard in tries:
        if hard[0].all():
            continue
        found = _relaxed_qp(B, nu, w, v, lo, hi, G, h, *hard)
        if found is None:
            continue
        iters += found[1]
        if found[2] in PRIMAL_INFEASIBLE and not hard[1]:
            if not hard[0].any():
                # OSQP says the box and the rows alone cannot hold: the exact LP of the
                # caller's prioritised_solve decides that, not ADMM's detection
                return None
            continue
        if found[2] not in _ACCEPTED:
            return None
        u = np.clip(found[0][: B.shape[1]], lo, hi)
        if not hard[1] and np.max(G @ u - h) > 1e-6 * max(1.0, float(np.max(np.abs(h)))):
            return None  # an inexact answer that leaves hard rows short: the exact path
        return u, iters
    return None


def _relaxed_qp(B, nu, w, v, lo, hi, G, h, hard, soft_rows):
    """One try of :func:`relaxed_rows_solve` (``hard``: rows of B met exactly)."""
    m, k = B.shape
    r = G.shape[0]
    soft = ~hard
    s = int(soft.sum())
    # The soft rows need only outweigh the effort (LEXICOGRAPHIC_WEIGHT), by priority
    # among themselves (v's ratios, priorities squared): a narrow weight range (10^2 to
    # 10^4 of the effort, not v's 10^6 to 10^8), so OSQP converges and its polish finds
    # the active set, and the rows hold to rounding.
    vs = lexicographic_weights(B, w)[soft] * (v[soft] / v.min())
    top = float(vs.max())
    Bs, Bh, Gs = sp.csr_matrix(B[soft]), sp.csr_matrix(B[hard]), sp.csr_matrix(G)
    weights = [w / top, vs / top]
    blocks = [[Bs, -sp.identity(s)], [sp.identity(k), None], [Gs, None]]
    lower = [nu[soft], np.maximum(lo, -OSQP_INF), np.full(r, -OSQP_INF)]
    upper = [nu[soft], np.minimum(hi, OSQP_INF), np.minimum(h, OSQP_INF)]
    if hard.any():
        blocks.append([Bh, None])
        lower.append(nu[hard])
        upper.append(nu[hard])
    if soft_rows:
        weights.append(np.full(r, 1e6))
        for row in blocks:
            row.append(None)
        blocks[2][-1] = -sp.identity(r)
        blocks.append([None, None, sp.identity(r)])
        lower.append(np.zeros(r))
        upper.append(np.full(r, OSQP_INF))
    return _solve_sparse(
        np.concatenate(weights), blocks, np.concatenate(lower), np.concatenate(upper)
    )


def _solve_sparse(weights, blocks, lower, upper):
    """OSQP on ``min 1/2 x' diag(weights) x`` s.t. ``lower <= A x <= upper``; ``A`` from
    ``blocks`` (``scipy.sparse.bmat``). Returns ``(x, iterations, status)`` or None."""
    A = sp.bmat(blocks, format="csc")
    solver = osqp.OSQP()
    solver.setup(
        sp.diags(weights, format="csc"), np.zeros(weights.size), A, lower, upper,
        verbose=False, eps_abs=1e-6, eps_rel=1e-6, polishing=True, polish_refine_iter=5,
        max_iter=2000,
    )  # fmt: skip
    res = solver.solve(raise_error=False)
    x = np.asarray(res.x, dtype=float)
    if not np.isfinite(x).all():
        return None
    return x, int(res.info.iter), res.info.status_val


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
