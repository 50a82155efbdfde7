"""The bounded allocation QP (33) with optional inequality rows, warm-started per call."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from swarm_env.allocation.active_set import active_set, retarget, working_set_solution
from swarm_env.allocation.box_kernel import available as kernel_available
from swarm_env.allocation.box_kernel import box_dual
from swarm_env.allocation.checks import (
    as_bounds,
    as_matrix,
    as_positive,
    as_row_ids,
    as_row_priorities,
    as_rows,
    as_vector,
    normalised_rows,
    replace_violation,
)
from swarm_env.allocation.dual import dual_solve, relaxed_solve
from swarm_env.allocation.fallback import relaxed_result, relaxed_rows_solve, wls_active_set
from swarm_env.allocation.lp import farkas_residual_bound, min_residual_lp
from swarm_env.allocation.osqp_problem import PRIMAL_INFEASIBLE, SOLVED, OsqpProblem
from swarm_env.allocation.pinv import pinv_solve, residual, row_scale, tolerance, within
from swarm_env.allocation.problem import TOLERANCES, AllocationProblem
from swarm_env.allocation.result import (
    DEFAULT_GAMMA,
    DEFAULT_TOL,
    PINV_RCOND,
    AllocationResult,
    default_priorities,
    replace_status,
)
from swarm_env.allocation.row_paths import RowPaths
from swarm_env.allocation.rows_kernel import available as rows_kernel_available
from swarm_env.validation import integer, positive_float

__all__ = ["QPAllocator"]

# OSQP's settings besides the tolerance and the iteration limit: infeasibility is
# re-verified exactly, so OSQP may stop early on it.
_OSQP_SETTINGS = dict(
    eps_prim_inf=1e-5, eps_dual_inf=1e-5, polishing=True, polish_refine_iter=5,
    check_termination=5, warm_starting=True,
)  # fmt: skip


class QPAllocator(RowPaths):
    """Reusable, warm-started bounded allocator.

    Solves ``min 1/2 u' W u  s.t.  B u = nu,  lower <= u <= upper,  G u <= h`` for a
    ``B`` that changes every call but keeps its shape; the inequality rows ``G u <= h``
    are optional and may change in number between calls.  Per call:

    1. The pinv solution is computed (SVD, :data:`PINV_RCOND` cutoff).  Without bounds
       and rows it is returned.  If it violates no bound and no row it is the QP optimum
       and is returned without calling a solver (fast path).  If it does not reach
       ``nu`` (``nu`` outside the range of a rank-deficient ``B``) no bounded ``u`` can
       either, so the fallback (step 5) is used directly.
    2. Warm path: the previous call's active set (bounds at their values, rows as
       equalities) is solved exactly, and accepted when the KKT conditions hold
       (method ``"working_set"``).  Along a rollout the active set rarely changes, so
       this is one small linear solve.  Without rows, the previous call's multipliers
       start step 3 instead (before the pinv, when a bound was active).
    3. The box alone by its dual (:mod:`.dual`: a projected Newton method in ``m``
       multipliers, warm-started; without rows compiled, :mod:`.box_kernel`): its
       optimum is the answer when it meets every row; a dual value above every primal
       value in the box proves the box infeasible.
    4. With sparse rows (a large swarm) one elastic QP (:mod:`.elastic`) settles the
       rest. Otherwise OSQP (``A = [B; I; G]``, rows normalised) identifies the active
       set, solved exactly and verified (``"osqp"``); near the feasibility boundary
       HiGHS LPs and the exact active-set method decide.
    5. No ``u`` meets ``B u = nu`` within the box (and rows): the box and the rows stay
       hard and ``B u = nu`` gives way by priority (the center exact where the box and
       the rows allow, temperature and potential in least squares under it; rows the
       box cannot meet give way by the least possible, level by level when the rows
       have priorities: :mod:`.fallback`),
       status ``"overridden"`` when the box alone would have allowed ``B u = nu`` (the
       rows overrode it), else ``"infeasible"``; ``shortfall`` says which rows gave way
       and by how much.

    Parameters
    ----------
    num_outputs : int
        ``m``, the length of ``nu`` (rows of ``B``; ``n + 2`` for the swarm).
    num_inputs : int
        ``k``, the length of ``u`` (columns of ``B``; ``n * M``).
    weights : array_like, shape (k,), optional
        Positive diagonal of ``W``; default ones.
    priorities : array_like, shape (m,), optional
        Positive row weights ``W_v`` of the infeasible fallback; default
        :func:`default_priorities` (centre 10, temperature 1, potential 1).
    eps : float, optional
        OSQP ``eps_abs`` and ``eps_rel`` of the main problem (row-normalised).
    tol : float, optional
        Relative equality tolerance, see :data:`DEFAULT_TOL`.
    gamma : float, optional
        Residual weight of the fallback, see :data:`DEFAULT_GAMMA`.
    max_iter : int, optional
        OSQP iteration limit.  Beyond it the exact LP/active-set path takes over.
    rcond : float, optional
        pinv singular-value cutoff, see :data:`PINV_RCOND`.
    dual : bool, optional
        Step 3 (the box by its dual); False goes from step 2 to OSQP, as for comparison.
    block : int, optional
        Inputs per member (the swarm's dimension ``n``): with sparse rows, the rows on
        one member's inputs are eliminated member by member in the dual's Newton steps
        (:mod:`.rows_kernel`); the answer does not depend on it, only the work does.

    Notes
    -----
    One call is an :class:`~swarm_env.allocation.problem.AllocationProblem`; the snap
    and row tolerances and the active-set iteration limits of every step are
    :data:`~swarm_env.allocation.problem.TOLERANCES`.
    OSQP problems are set up at the first call that needs one (one per number of row
    slots, a power of two); copies and pickles drop them (rebuilt when needed).
    """

    def __init__(
        self,
        num_outputs: int,
        num_inputs: int,
        *,
        weights: object = None,
        priorities: object = None,
        eps: float = 1e-5,
        tol: float = DEFAULT_TOL,
        gamma: float = DEFAULT_GAMMA,
        max_iter: int = 1000,
        rcond: float = PINV_RCOND,
        dual: bool = True,
        block: int = 1,
    ) -> None:
        self.num_outputs = m = integer("num_outputs", num_outputs, 1)
        self.num_inputs = k = integer("num_inputs", num_inputs, 1)
        self.eps = positive_float("eps", eps)
        self.tol = positive_float("tol", tol)
        self.gamma = positive_float("gamma", gamma)
        self.rcond = positive_float("rcond", rcond)
        self.max_iter = integer("max_iter", max_iter, 1)
        self.dual = bool(dual)
        self.block = integer("block", block, 1)
        if weights is None:
            self.weights = np.ones(k)
            self._dsqrt: np.ndarray | None = None
        else:
            self.weights = as_positive(weights, "weights", k, "k")
            self._dsqrt = 1.0 / np.sqrt(self.weights)
        if priorities is None:
            self.priorities = default_priorities(m)
        else:
            self.priorities = as_positive(priorities, "priorities", m, "m")
        self._problems: dict[int, OsqpProblem] = {}
        self._ray: np.ndarray | None = None  # last verified infeasibility ray (box only)
        self._ws: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None = None
        # Infeasible fallback: residual weights gamma * priorities^2, last answer.
        self._fb_v = self.gamma * self.priorities**2
        self._fb_u: np.ndarray | None = None
        self._y: np.ndarray | None = None  # dual multipliers of B's rows (warm start)
        self._fb_y: np.ndarray | None = None  # the same for the relaxed problem
        self._box_warm = False  # the next box-only call starts from _y (step 2)
        self._mu: tuple | None = None  # sparse rows' warm start: (ids, mu, y)

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_problems"] = {}  # compiled OSQP solvers: rebuilt on demand
        return state

    # ----------------------------------------------------------------- public
    @property
    def has_warm_start(self) -> bool:
        """Whether the next call first tries the last call's active set (step 2), which
        it does before the pinv fast path: a caller that takes the pinv answer itself
        (the batched env) must call :meth:`solve` while this holds."""
        return self._ws is not None or self._box_warm

    def solve(
        self,
        B: object,
        nu: object,
        lower: object = None,
        upper: object = None,
        *,
        G: object = None,
        h: object = None,
        row_ids: object = None,
        row_priorities: object = None,
    ) -> AllocationResult:
        """Allocate ``u`` for one ``(B, nu)``.

        Parameters
        ----------
        B : array_like, shape (num_outputs, num_inputs)
            Effectiveness matrix.
        nu : array_like, shape (num_outputs,)
            Virtual input.
        lower, upper : float or array_like of shape (num_inputs,), optional
            Bounds on ``u`` (``None`` or ``+-inf`` for none).
        G, h : array_like of shape (r, num_inputs) and (r,), optional
            Hard inequality rows ``G u <= h`` (``h = +inf`` disables a row).
        row_ids : array_like of int, shape (r,), optional
            A name for each row that stays the same across calls (a pair of members, a
            member's grip side): with sparse rows, a row seen on the last call starts
            from its multiplier there.
        row_priorities : array_like, shape (r,), optional
            Each row's rank in the relaxation, when the box cannot meet every row: rows
            of a larger priority give way only by what the box cannot spare them whatever
            the rows below do (the barriers between members above the robots' grip and
            speed limits). Default: one level, the least largest excess over all rows.

        Returns
        -------
        AllocationResult
            Never raises for infeasible problems; see :mod:`swarm_env.allocation`.

        Raises
        ------
        InvalidValueError
            Wrong shapes, non-finite ``B``/``nu``/``G``, NaN bounds or ``lower > upper``.
        """
        m, k = self.num_outputs, self.num_inputs
        B = as_matrix(B, shape=(m, k))
        nu = as_vector(nu, "nu", m, "num_outputs")
        lo, hi = as_bounds(lower, upper, k)
        ids = as_row_ids(row_ids, h) if G is not None else None
        ranks = as_row_priorities(row_priorities, h) if G is not None else None
        rows = as_rows(G, h, k)
        rows, ids, ranks = normalised_rows(rows, ids, ranks)
        p = AllocationProblem(
            B, nu, lo, hi, tolerance(self.tol, nu), rows, row_ids=ids, row_priorities=ranks
        )

        boxed = bool(np.isfinite(lo).any() or np.isfinite(hi).any())
        if rows is None and boxed and self._box_warm:  # last call's multipliers first
            found = self._kernel(p)
            if found is not None:
                return found
        if self._ws is not None and (boxed or rows is not None):
            # Along a rollout the active set rarely changes: try last call's first.
            at_lo, at_hi, act = self._ws
            if rows is None:
                act = None
            elif act is not None and act.shape[0] != rows[0].shape[0]:
                act = None
            found = self._exact(p, at_lo, at_hi, act)
            if found is not None:
                return self._optimal(p, *found[:2], 0, "working_set", found[2])
        u_p, rank = pinv_solve(B, nu, self._dsqrt, self.rcond)
        res_p = residual(B, u_p, nu)
        rank_deficient = rank < m
        if rows is None and not boxed:
            status = "rank_deficient" if rank_deficient else "unconstrained"
            return AllocationResult(u_p, status, res_p, 0, "pinv", res_p <= p.tol)
        p = p.replace(start=u_p)
        violated = None if rows is None else rows[0] @ u_p > rows[1]
        if res_p > p.tol:
            # nu is outside range(B): no u at all, let alone a bounded one, reaches it.
            if rows is None:
                return self._fallback(p, 0)
            return self._generate(p, violated, fallback=True)
        if within(u_p, lo, hi) and (rows is None or not violated.any()):
            # Nothing active at the unconstrained optimum => it is the QP optimum.
            self._ws = None
            return AllocationResult(u_p, "optimal", res_p, 0, "pinv", True)
        sparse_rows = rows is not None and sp.issparse(rows[0])
        if sparse_rows and not rank_deficient and self.dual and rows_kernel_available():
            return self._sparse_dual(p)
        if rows is None and not rank_deficient and self.dual and kernel_available():
            found = self._kernel(p)
            if found is not None:
                return found
        if rank_deficient:
            # Aim at the reachable projection of nu so that the equality rows are
            # consistent (a zero row must not meet a tiny nonzero target); every residual
            # bound below then loses at most the slack |nu - target|.
            target = B @ u_p
            p = p.replace(target=target, slack=float(np.max(np.abs(nu - target))))
        else:
            # Clip and re-solve: the bounds and rows the pinv violates, held.
            found = self._exact(p, u_p < lo, u_p > hi, violated)
            if found is not None:
                return self._optimal(p, *found[:2], 0, "working_set", found[2])
        if rows is not None:
            if not rank_deficient and self.dual:
                # The box alone first (the dual, fast): infeasible there is infeasible with
                # the rows; its optimum, if it meets every row, is the optimum with them.
                sol = self._box_dual(p)
                if sol.status == "infeasible":  # no B u = nu in the box: the relaxation
                    return self._fallback(p.replace(start=np.clip(sol.u, lo, hi)), sol.iterations)
                if sol.status == "converged":
                    violated = rows[0] @ sol.u > rows[1] + p.row_tol
                    if not violated.any():
                        return replace_violation(self._dual_answer(p, sol), rows)
                    if sp.issparse(rows[0]):
                        return self._elastic(p)
                    found = self._rows_dual(p)
                    return found if found is not None else self._generate(p, violated, box_ok=True)
            return self._generate(p, violated)
        if self._ray is not None:
            if farkas_residual_bound(B, p.target, lo, hi, self._ray) - p.slack > p.tol:
                # Last call's infeasibility proof still holds: no need for the main QP.
                return self._fallback(p, 0)
            self._ray = None
        if not rank_deficient and self.dual:
            found = self._dual(p)
            if found is not None:
                return found
        return self._solve_bounded(p)

    # ----------------------------------------------------------------- internals
    def _optimal(self, p: AllocationProblem, u, res, iters, method, ws) -> AllocationResult:
        """An optimal answer; its active set ``ws`` (``(at_lo, at_hi, rows held)``)
        becomes the next call's warm start."""
        self._ws = ws
        return AllocationResult(u, "optimal", res, iters, method, True, p.violation(u))

    def _from_point(self, p: AllocationProblem, u, iters, method) -> AllocationResult:
        """:meth:`_optimal` for an answer whose active set is read off ``u``.

        The answer returned is that active set's exact solution when the KKT check
        accepts it, so it depends on the problem and the active set only, not on the
        path a solver took to it (a copied allocator returns the same forces).
        """
        snap = TOLERANCES.scaled(TOLERANCES.exact_snap, u)
        at_lo = u <= p.lo + snap
        at_hi = (u >= p.hi - snap) & ~at_lo
        act = None
        if p.rows is not None:
            act = p.rows[0] @ u >= p.rows[1] - p.row_tol
        exact = self._exact(p, at_lo, at_hi, act)
        if exact is not None:
            return self._optimal(p, *exact[:2], iters, method, exact[2])
        # the solver stopped but its answer failed the KKT check: say so
        self._ws = None
        r = p.residual(u)
        return AllocationResult(
            u, "solver_inaccurate", r, iters, method, r <= p.tol, p.violation(u)
        )

    def _exact(self, p: AllocationProblem, at_lo, at_hi, act):
        """``(u, residual, working set)`` if the working set is optimal, else None (rows
        of ``B`` that vanish, with their target within ``tol``, are left out of the check)."""
        G, h = (None, None) if p.rows is None else p.rows
        B, nu = p.B, p.nu
        _, zero = row_scale(B, self.rcond)
        if zero.any() and np.abs(nu[zero]).max() <= p.tol:
            B, nu = B[~zero], nu[~zero]
        out = working_set_solution(B, nu, self.weights, p.lo, p.hi, at_lo, at_hi, p.tol, G, h, act)
        return None if out is None else (out[0], out[1], (at_lo, at_hi, act))

    def _box_dual(self, p: AllocationProblem):
        """:func:`~.dual.dual_solve` of the box-bounded QP (rows left out), warm-started."""
        m = self.num_outputs
        exact_rows = np.full(m, np.inf)
        sol = dual_solve(
            p.B, p.nu, m, self.weights, p.lo, p.hi, exact_rows, self._y, tol=0.5 * p.tol
        )
        self._y = sol.y.copy() if sol.status == "converged" else None
        return sol

    def _dual_answer(self, p: AllocationProblem, sol) -> AllocationResult:
        """The box-bounded optimum from a converged dual: its active set's exact solution
        if that passes the KKT check, else ``u(y)`` (``B u = nu`` to tol)."""
        box = p.without_rows()
        z = (p.B.T @ sol.y) / self.weights
        exact = self._exact(box, z <= p.lo, z >= p.hi, None)
        if exact is not None:
            return self._optimal(box, *exact[:2], sol.iterations, "dual", exact[2])
        self._ws = None
        r_u = p.residual(sol.u)
        return AllocationResult(sol.u, "optimal", r_u, sol.iterations, "dual", r_u <= p.tol)

    def _kernel(self, p: AllocationProblem) -> AllocationResult | None:
        """The box-bounded QP (no rows) by the compiled dual (:mod:`.box_kernel`): the
        optimum, the fallback when it proves the box infeasible, or None (not settled)."""
        sol = box_dual(p.B, p.nu, self.weights, p.lo, p.hi, self._y, tol=0.5 * p.tol)
        self._box_warm = sol.status == "converged" and sol.active
        self._y = sol.y if sol.status == "converged" else None
        if sol.status == "infeasible":
            return self._fallback(p.replace(start=sol.u), sol.iterations)
        if sol.status != "converged":
            return None
        self._ws, r = None, p.residual(sol.u)
        return AllocationResult(sol.u, "optimal", r, sol.iterations, "dual", r <= p.tol)

    def _dual(self, p: AllocationProblem) -> AllocationResult | None:
        """The box-bounded QP (no rows) by its dual: the optimum, the fallback when the
        dual proves the box infeasible, or None when it did not settle (OSQP decides)."""
        sol = self._box_dual(p)
        if sol.status == "converged":
            return self._dual_answer(p, sol)
        if sol.status == "infeasible":
            return self._fallback(p.replace(start=np.clip(sol.u, p.lo, p.hi)), sol.iterations)
        return None

    def _problem(self, Bn: np.ndarray, slots: int) -> OsqpProblem:
        prob = self._problems.get(slots)
        if prob is None:
            eps = self.eps
            prob = OsqpProblem(
                self.weights, Bn, slots, eps_abs=eps, eps_rel=eps, max_iter=self.max_iter,
                **_OSQP_SETTINGS,
            )  # fmt: skip
            self._problems[slots] = prob
        return prob

    def _run_osqp(self, p: AllocationProblem):
        """Load and solve the OSQP problem; returns ``(status, iters, polished, x, s, zero)``."""
        s, zero = row_scale(p.B, self.rcond)
        Bn = p.B / s[:, None]
        Bn[zero] = 0.0
        tn = p.target / s
        tn[zero] = 0.0
        rows = p.rows
        slots = 0 if rows is None else max(4, 1 << (rows[0].shape[0] - 1).bit_length())
        prob = self._problem(Bn, slots)
        G, h = (None, None) if rows is None else rows
        updated = prob.load(Bn, tn, p.lo, p.hi, G, h)
        if not prob.warm:
            # After an infeasible solve the ADMM duals diverged: restart from the pinv.
            prob.warm_start(np.clip(p.start, p.lo, p.hi))
        status, iters, polished, x = prob.solve()
        finite = bool(np.isfinite(x).all())
        prob.warm = updated and finite and status == SOLVED
        return status if updated else -1, iters, polished, x if finite else None, s, zero, prob

    def _solve_bounded(self, p: AllocationProblem) -> AllocationResult:
        """Steps 3-4 without rows."""
        m = self.num_outputs
        B, lo, hi, tol = p.B, p.lo, p.hi, p.tol
        status, iters, polished, x, s, zero, prob = self._run_osqp(p)
        if x is not None and status != -1:
            u = np.clip(x, lo, hi)
            exact = self._identified(p, u)
            if exact is not None:
                return self._optimal(p, *exact[:2], iters, "osqp", exact[2])
            r = p.residual(u)
            if r <= tol and status == SOLVED and polished:
                return self._from_point(p, u, iters, "osqp")
            if r <= tol:
                # Feasible, but only to ADMM accuracy (eps) when polishing failed or the
                # iteration limit hit: refine exactly from this point.
                return self._refine(p, u, iters)
            if status in PRIMAL_INFEASIBLE:
                y = prob.certificate()[:m] / s
                y[zero] = 0.0
                if farkas_residual_bound(B, p.target, lo, hi, y) - p.slack > tol:
                    self._ray = y
                    return self._fallback(p, iters)
        lp = min_residual_lp(B, p.target, lo, hi)
        if lp is None:  # pragma: no cover - HiGHS failing on this tiny LP
            return replace_status(self._fallback(p, iters), "solver_inaccurate")
        _, u_lp, nit, ray = lp
        iters += nit
        if p.residual(u_lp) > tol:
            if farkas_residual_bound(B, p.target, lo, hi, ray) - p.slack > tol:
                self._ray = ray
            return self._fallback(p, iters)
        return self._refine(p, u_lp, iters)

    def _identified(self, p: AllocationProblem, u: np.ndarray):
        """Exact solution on the active set that an (approximate) ``u`` identifies."""
        snap = TOLERANCES.scaled(TOLERANCES.identify_snap, u)
        at_lo = u - p.lo <= snap
        at_hi = (p.hi - u <= snap) & ~at_lo
        act = None
        if p.rows is not None:
            G, h = p.rows
            act = G @ u >= h - TOLERANCES.scaled(TOLERANCES.identify_snap, h)
        return self._exact(p, at_lo, at_hi, act)

    def _refine(self, p: AllocationProblem, u0: np.ndarray, iters: int) -> AllocationResult:
        """Exact QP optimum (no rows) from a bounded ``u0`` with ``B u0 ~= nu`` (active set)."""
        lo, hi = p.lo, p.hi
        # Snap near-active components onto their bounds (OSQP leaves them ~eps inside)
        # so the initial working set is right; u0 moves by at most that much.
        snap = TOLERANCES.scaled(TOLERANCES.refine_snap, u0)
        u0 = np.where(u0 - lo <= snap, lo, np.where(hi - u0 <= snap, hi, u0))
        u, converged, it, at_lo, at_hi, _ = active_set(
            p.B, self.weights, lo, hi, u0, max_iter=TOLERANCES.iteration_limit(self.num_inputs)
        )
        iters += it
        if converged:
            # Optimal for the target B u0 (within tol of nu); move onto nu itself if the
            # same working set allows it.
            cand = retarget(p.B, p.nu, self.weights, lo, hi, u, at_lo, at_hi)
            if cand is not None and p.residual(cand) < p.residual(u):
                u = cand
        u = np.clip(u, lo, hi)
        r = p.residual(u)
        if r > p.tol:  # pragma: no cover - the active set keeps B u = B u0 to rounding
            u, r = u0, p.residual(u0)
        if converged:
            return self._from_point(p, u, iters, "active_set")
        return AllocationResult(u, "solver_inaccurate", r, iters, "active_set", r <= p.tol)

    def _fallback(
        self, p: AllocationProblem, iters: int, *, box_ok: bool = False
    ) -> AllocationResult:
        """Step 5: no ``u`` meets ``B u = nu`` within the box (and rows); ``p.start``
        warm-starts the bounded least squares when no earlier answer does."""
        self._ws = None
        B, nu, lo, hi, tol, rows = p.B, p.nu, p.lo, p.hi, p.tol, p.rows
        w, v, pri = self.weights, self._fb_v, self.priorities
        if rows is None:
            relaxed = relaxed_solve(B, nu, w, pri, lo, hi, tol, self._fb_y)
            if relaxed is not None:
                u, self._fb_y, it = relaxed
                return relaxed_result(B, nu, np.clip(u, lo, hi), tol, iters + it, None, False)
            self._fb_y = None
        else:
            u, it, converged = relaxed_rows_solve(
                B, nu, w, pri, lo, hi, *rows, tol, row_priorities=p.row_priorities
            )
            result = relaxed_result(B, nu, u, tol, iters + it, rows, box_ok)
            return result if converged else replace_status(result, "solver_inaccurate")
        # Warm start from the previous fallback answer: in a saturated stretch of a
        # rollout the active bounds barely change, so a few iterations suffice.
        u0 = p.start if self._fb_u is None else self._fb_u
        # An unconverged WLS answer (iteration cap) is still a bounded best effort.
        limit = TOLERANCES.iteration_limit(self.num_inputs)
        u, _, it = wls_active_set(B, nu, w, v, lo, hi, u0, max_iter=limit)
        iters += it
        method = "wls"
        if not np.isfinite(u).all():  # pragma: no cover - only with absurd data scales
            u, method = p.start, "clip"
        u = np.clip(u, lo, hi)
        self._fb_u = u.copy()  # the caller may modify the returned array
        r = p.residual(u)
        viol = p.violation(u)
        # Infeasibility was established before getting here, so r <= tol should not
        # happen; if it does, do not claim infeasibility.
        status = "infeasible" if r > tol else "solver_inaccurate"
        ok = r <= tol and viol == 0.0
        return AllocationResult(u, status, r, iters, method, ok, viol, shortfall=B @ u - nu)
