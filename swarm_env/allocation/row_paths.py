"""The allocation QP's paths with inequality rows (a mixin of :class:`.qp.QPAllocator`).

With rows ``G u <= h`` (the safe allocation's barriers, grip and speed limits) the
allocator settles a call by the dual with every row at once (dense rows), one elastic QP
(sparse rows, a large swarm), or constraint generation through OSQP and the exact
active-set method; each falls back to the relaxation (:mod:`.fallback`) when the rows
override ``B u = nu``. The methods use the allocator's state (its warm starts and its
box-only paths); they are kept apart from the box-only paths of :mod:`.qp` by concern.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from swarm_env.allocation.active_set import active_set
from swarm_env.allocation.box_kernel import box_dual
from swarm_env.allocation.checks import dense
from swarm_env.allocation.dual import rows_dual
from swarm_env.allocation.fallback import relaxed_rows_solve
from swarm_env.allocation.lp import min_residual_lp
from swarm_env.allocation.pinv import within
from swarm_env.allocation.problem import TOLERANCES, AllocationProblem
from swarm_env.allocation.result import AllocationResult
from swarm_env.allocation.rows_kernel import rows_dual_sparse

__all__ = ["RowPaths"]

# Rounds of constraint generation before the last answer is returned as it is.
_MAX_ROUNDS = 8


class RowPaths:
    """The row paths of :class:`~swarm_env.allocation.qp.QPAllocator` (steps 3-5 of its
    docstring with rows); see there."""

    def _rows_dual(self, p: AllocationProblem) -> AllocationResult | None:
        """The QP with its rows by the dual (the box alone allows ``B u = nu``): the optimum,
        the relaxed answer when the rows override ``B u = nu``, or None (not settled)."""
        sol = rows_dual(p.B, p.nu, self.weights, p.lo, p.hi, *p.rows, p.tol, self._y)
        if sol.status == "infeasible":
            return self._fallback(p.replace(start=sol.u), sol.iterations, box_ok=True)
        if sol.status != "converged":
            return None
        if not sp.issparse(p.rows[0]):  # its active set's exact answer, the next warm start
            return self._from_point(p, sol.u, sol.iterations, "dual")
        self._ws = None
        r, viol = p.residual(sol.u), p.violation(sol.u)
        ok = r <= p.tol and viol <= p.row_tol
        return AllocationResult(sol.u, "optimal", r, sol.iterations, "dual", ok, viol)

    def _sparse_dual(self, p: AllocationProblem) -> AllocationResult:
        """Sparse rows (a large swarm) by the compiled duals: the box alone first (its
        optimum is the answer when it meets every row; its infeasibility is the
        problem's), then every row at once (:mod:`.rows_kernel`), warm-started from the
        last call's multipliers of the rows with the same ids. The elastic QP settles
        what the dual leaves open; a proof that the rows override ``B u = nu`` goes to the
        relaxation."""
        w, lo, hi, ids = self.weights, p.lo, p.hi, p.row_ids
        G, h = p.rows
        box = box_dual(p.B, p.nu, w, lo, hi, self._y, tol=0.5 * p.tol)
        self._box_warm, self._ws = False, None
        self._y = box.y if box.status == "converged" else None
        if box.status == "infeasible":  # no B u = nu in the box: the relaxation
            return self._fallback(p.replace(start=box.u), box.iterations)
        if box.status == "converged":
            excess = float(np.max(G @ box.u - h))
            if excess <= p.row_tol:  # the box's optimum meets every row
                self._mu = None
                r, viol = p.residual(box.u), max(0.0, excess)
                ok = r <= p.tol
                return AllocationResult(box.u, "optimal", r, box.iterations, "dual", ok, viol)
        y0, mu0 = _row_start(self._mu, ids)
        sol = rows_dual_sparse(
            p.B, p.nu, w, lo, hi, G, h, self._y if y0 is None else y0, mu0,
            tol=0.5 * p.tol, row_tol=0.1 * p.row_tol, block=self.block,
        )  # fmt: skip
        iters = box.iterations + sol.iterations
        if sol.status == "converged":
            bound = np.flatnonzero(sol.mu < 0.0)
            self._mu = None if ids is None else (*_sorted(ids[bound], sol.mu[bound]), sol.y)
            r, viol = p.residual(sol.u), p.violation(sol.u)
            ok = r <= p.tol and viol <= p.row_tol
            return AllocationResult(sol.u, "optimal", r, iters, "dual", ok, viol)
        self._mu = None
        if sol.status == "infeasible":  # the rows override B u = nu
            return self._fallback(p, iters, box_ok=box.status == "converged")
        return self._elastic(p)

    def _elastic(self, p: AllocationProblem) -> AllocationResult:
        """Sparse rows, the box alone allowing ``B u = nu``: one elastic QP settles it (its
        active set's exact answer is the next warm start), else the relaxed answer."""
        args = (p.B, p.nu, self.weights, self.priorities, p.lo, p.hi, *p.rows, p.tol)
        u, iters, converged = relaxed_rows_solve(*args, exact=True)
        r, viol = p.residual(u), p.violation(u)
        if r > p.tol or viol > p.row_tol:  # the rows override B u = nu: least squares
            return self._fallback(p, iters, box_ok=True)
        exact = self._identified(p, u)
        if exact is not None:
            return self._optimal(p, *exact[:2], iters, "elastic", exact[2])
        self._ws = None
        return AllocationResult(u, "optimal", r, iters, "elastic", converged, viol)

    def _generate(
        self,
        p: AllocationProblem,
        start: np.ndarray,
        *,
        fallback: bool = False,
        box_ok: bool | None = None,
    ) -> AllocationResult:
        """Rows by constraint generation: solve with the rows known to matter (``start``,
        then more), add the ones the answer violates, repeat (exact: an answer optimal
        with a subset of the rows that meets all of them is optimal with all; the QP
        stays small). ``fallback``: every round is step 5 (no u meets B u = nu)."""
        G, h = p.rows
        row_tol = p.row_tol
        use = start.copy()
        iters = 0
        box: dict[str, bool] = {} if box_ok is None else {"ok": box_ok}  # the same each round
        for _ in range(_MAX_ROUNDS):
            ranks = None if p.row_priorities is None or not use.any() else p.row_priorities[use]
            sub = p.replace(
                rows=(dense(G[use]), h[use]) if use.any() else None,
                row_ids=None,
                row_priorities=ranks,
            )
            if fallback:
                res = self._fallback(sub, 0, box_ok=False)
            elif sub.rows is None:
                res = self._solve_bounded(sub.replace(slack=0.0))
            else:
                res = self._solve_rows(sub, box)
            iters += res.iterations
            gu = G @ res.u
            extra = (gu - h > row_tol) & ~use
            if not extra.any():
                break
            use |= extra
        viol = max(0.0, float(np.max(gu - h)))
        if res.status == "optimal" and self._ws is not None:
            # the rows held at this answer, as a mask over all rows: the next warm start
            self._ws = (self._ws[0], self._ws[1], gu >= h - row_tol)
        feasible = res.feasible and viol <= row_tol
        return AllocationResult(
            res.u, res.status, res.residual, iters, res.method, feasible, viol, res.shortfall
        )

    def _solve_rows(self, p: AllocationProblem, box=None) -> AllocationResult:
        """Steps 3-5 with inequality rows (``box`` caches the box-only check across the
        rounds of one constraint generation)."""
        B, lo, hi, tol = p.B, p.lo, p.hi, p.tol
        G, h = p.rows
        status, iters, _, x, *_ = self._run_osqp(p)
        if x is not None and status != -1:
            exact = self._identified(p, np.clip(x, lo, hi))
            if exact is not None:
                return self._optimal(p, *exact[:2], iters, "osqp", exact[2])
        lp = min_residual_lp(B, p.target, lo, hi, G, h)
        if lp is not None:
            rho, u_lp, nit, _ = lp
            iters += nit
            if p.residual(u_lp) <= tol:
                limit = TOLERANCES.iteration_limit(self.num_inputs)
                u, converged, it, *_ = active_set(B, self.weights, lo, hi, u_lp, limit, G, h)
                iters += it
                u = np.clip(u, lo, hi)
                if converged and p.residual(u) <= tol:
                    return self._from_point(p, u, iters, "active_set")
                viol = p.violation(u_lp)
                r = p.residual(u_lp)
                return AllocationResult(
                    u_lp, "solver_inaccurate", r, iters, "active_set", r <= tol, viol
                )
        box_ok = within(p.start, lo, hi)
        if not box_ok:
            if box is not None and "ok" in box:
                box_ok = box["ok"]
            else:
                plain = min_residual_lp(B, p.target, lo, hi)
                box_ok = plain is not None and p.residual(plain[1]) <= tol
                if box is not None:
                    box["ok"] = box_ok
        return self._fallback(p, iters, box_ok=box_ok)


def _sorted(ids: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(ids, values)`` ordered by id (for :func:`numpy.searchsorted`)."""
    order = np.argsort(ids, kind="stable")
    return ids[order], values[order]


def _row_start(state: tuple | None, ids: np.ndarray | None):
    """The multipliers ``(y, mu)`` a warm ``state`` (``(ids, mu, y)`` of the last call)
    gives the rows named ``ids`` (zero for new rows), or Nones (no state, or no row with a
    nonzero multiplier on the last call)."""
    if ids is None or state is None or state[0].size == 0:
        return None, None
    known, mu, y = state
    at = np.minimum(np.searchsorted(known, ids), known.size - 1)
    return y, np.where(known[at] == ids, mu[at], 0.0)
