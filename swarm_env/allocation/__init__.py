"""Control allocation: per-member forces ``u`` that realise the virtual inputs ``nu``.

The swarm controller asks for a virtual input ``nu`` (length ``m = n + 2``: centre
acceleration (n), temperature rate, second derivative of the potential) and the
allocation looks for stacked member forces ``u`` (length ``k = n * M``, member-major)
with ``B u = nu``, where ``B`` (shape ``(m, k)``) is the effectiveness matrix.  The
temperature row of ``B`` vanishes when the swarm is at rest (or all velocities are
equal and ``wtil`` is proportional to ``wbar``) and the potential row when all members
sit at the centre, so ``B`` can lose rank.

Two allocation laws are provided:

``"pinv"``
    Weighted minimum-norm solution ``u = W^-1 B' (B W^-1 B')^-1 nu``, computed with an
    SVD of ``B W^-1/2``.  Singular values below ``rcond * s_max`` (``rcond = 1e-9`` by
    default, :data:`PINV_RCOND`) are dropped, so a rank-deficient ``B`` never causes a
    division by zero: the answer is then the minimum-norm least-squares solution.
    ``pinv`` ignores bounds, so passing bounds with ``method="pinv"`` raises
    ``ValueError`` (silently clipping would break ``B u = nu`` without saying so).
``"qp"``
    ``min 1/2 u' W u  s.t.  B u = nu,  lower <= u <= upper`` solved with OSQP by
    :class:`QPAllocator` (warm-started, fixed sparsity pattern).  Without bounds it is
    the pinv solution.  When the pinv solution already satisfies the bounds it *is* the
    QP optimum (the bounds are inactive), so OSQP is skipped: this fast path is what
    makes the QP cheap in a rollout where the bounds are rarely active.  Near the
    feasibility boundary, where ADMM stalls, an LP decides feasibility and an exact
    active-set method finishes the QP.  When no bounded ``u`` satisfies ``B u = nu``
    the always-feasible bounded weighted least-squares problem (QCAT ``wls_alloc``)
    is solved instead, with the temperature and potential rows prioritised.  See
    :class:`QPAllocator` for the decision rule.

Status values (:attr:`AllocationResult.status`)
-----------------------------------------------
``"optimal"``
    ``B u = nu`` holds to the tolerance and the bounds hold; ``u`` minimises
    ``u' W u`` among such inputs (the QP optimum, possibly via the pinv fast path).
``"unconstrained"``
    pinv solution of a full-rank problem without bounds (``B u = nu`` exactly).
``"rank_deficient"``
    pinv solution where ``B`` lost row rank (a singular value was dropped, or fewer
    inputs than rows): the minimum-norm least-squares answer.  ``residual`` tells
    whether ``nu`` was in the range of ``B`` (then ``B u = nu`` still holds and
    ``feasible`` is True).  Only without bounds; with bounds the status is
    ``"optimal"`` or ``"infeasible"``.
``"infeasible"``
    No ``u`` within the bounds meets ``B u = nu`` to the tolerance (bounds too tight,
    or ``nu`` outside the range of ``B``).  The returned ``u`` is the bounded
    best-effort weighted least-squares answer; the temperature and potential rows are
    prioritised over the centre rows.
``"solver_inaccurate"``
    Every exact path failed to certify optimality (OSQP at its iteration limit *and*
    the active-set refinement stalled at a degenerate vertex, or HiGHS failed) and the
    best bounded answer is returned; check ``feasible`` / ``residual``.  Not observed
    in the tests and benchmarks, but never an exception.

In every status ``u`` is finite, and whenever bounds were given they hold exactly:
the final answer is clipped to ``[lower, upper]`` to remove solver tolerance (the
reported ``residual`` is that of the clipped ``u``).  The allocation never raises for
infeasible bounds; it raises ``ValueError`` only for malformed inputs.

The tolerance is ``tol * max(1, max|nu|)`` on ``max|B u - nu|`` (``tol = 1e-6`` by
default, :data:`DEFAULT_TOL`).  A bounded problem is reported ``"optimal"`` exactly
when the smallest residual reachable within the bounds is below it, so the QP status
agrees with :func:`min_feasible_bound`: for ``-b <= u <= b`` it is ``"optimal"`` when
``b >= min_feasible_bound(B, nu)`` and ``"infeasible"`` when ``b`` is clearly below.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from swarm_env.allocation.exact import (
    DEFAULT_TOL,
    METHODS,
    PINV_RCOND,
    _active_set,
    _as_bounds,
    _as_matrix,
    _as_positive,
    _as_vector,
    _check_method,
    _farkas_residual_bound,
    _min_residual_lp,
    _pinv_solve,
    _residual,
    _retarget,
    _tolerance,
    _within,
    _wls_active_set,
    min_feasible_allocation,
    min_feasible_bound,
)

__all__ = [
    "DEFAULT_GAMMA",
    "DEFAULT_TOL",
    "METHODS",
    "PINV_RCOND",
    "STATUSES",
    "AllocationResult",
    "QPAllocator",
    "allocate",
    "default_priorities",
    "min_feasible_allocation",
    "min_feasible_bound",
]

#: All values :attr:`AllocationResult.status` can take.
STATUSES: tuple[str, ...] = (
    "optimal",
    "unconstrained",
    "rank_deficient",
    "infeasible",
    "solver_inaccurate",
)
#: Weight of the (prioritised) residual against the effort in the infeasible fallback.
DEFAULT_GAMMA: float = 1e6

_SOLVED = osqp.SolverStatus.OSQP_SOLVED
_PRIMAL_INFEASIBLE = (
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE,
)
# osqp's OSQP_INFTY: bounds beyond it are "no bound" (the public wrapper clamps to it).
_OSQP_INF = 1e30


@dataclass(frozen=True, eq=False)
class AllocationResult:
    """Outcome of one allocation.

    Attributes
    ----------
    u : numpy.ndarray, shape (k,)
        Stacked member forces (member-major).  Always finite; within the bounds when
        bounds were given.
    status : str
        One of :data:`STATUSES`; see the module docstring.
    residual : float
        ``max|B u - nu|`` of the returned ``u``.
    iterations : int
        Solver iterations spent (OSQP ADMM + LP simplex + active-set iterations);
        0 for the pinv / fast path.
    method : str
        Algorithm that produced ``u``: ``"pinv"`` (SVD pseudo-inverse, also the QP
        fast path), ``"osqp"`` (equality-constrained QP), ``"active_set"`` (exact
        refinement used when OSQP is inaccurate near the feasibility boundary),
        ``"wls"`` (bounded weighted least-squares fallback) or ``"clip"`` (clipped
        pinv, last resort when every solver failed).
    feasible : bool
        True when ``residual`` is within the tolerance (``B u = nu`` holds) and the
        bounds hold.
    """

    u: np.ndarray
    status: str
    residual: float
    iterations: int
    method: str
    feasible: bool


# --------------------------------------------------------------------------- validation


def default_priorities(num_outputs: int) -> np.ndarray:
    """Default row priorities of the infeasible fallback.

    Centre rows get 1, the last two rows (temperature rate, potential second
    derivative) get 10, so that when ``B u = nu`` cannot hold the shape of the swarm
    (temperature, potential) is kept in preference to the centre acceleration.

    Parameters
    ----------
    num_outputs : int
        ``m``, the length of ``nu``.

    Returns
    -------
    numpy.ndarray, shape (m,)
    """
    pri = np.ones(num_outputs)
    if num_outputs >= 3:
        pri[-2:] = 10.0
    return pri


class _Osqp:
    """One OSQP problem with a fixed sparsity pattern, updated and solved in place.

    Updates and solves go straight to the compiled solver object when the installed
    osqp exposes it (osqp >= 1.0: ``OSQP._solver``): the public wrapper rebuilds an
    info namespace and a derivative cache on every call, ~15 us, which is a quarter of
    a warm solve at M = 6.  Otherwise the public API is used.
    """

    def __init__(
        self, P: sp.csc_matrix, A: sp.csc_matrix, l: np.ndarray, u: np.ndarray, **settings: object
    ) -> None:
        self.solver = osqp.OSQP()
        self.solver.setup(P, np.zeros(P.shape[0]), A, l, u, verbose=False, **settings)
        raw = getattr(self.solver, "_solver", None)
        needed = ("update_data_vec", "update_data_mat", "solve", "info", "solution")
        self.raw = raw if raw is not None and all(hasattr(raw, a) for a in needed) else None
        self._cert: np.ndarray | None = None
        self._result: object = None

    def update(
        self, Ax: np.ndarray, l: np.ndarray, u: np.ndarray, Px: np.ndarray | None = None
    ) -> bool:
        """New ``A`` data (fixed pattern order), bounds and optionally ``P`` data."""
        if self.raw is None:
            if Px is None:
                self.solver.update(Ax=Ax, l=l, u=u)
            else:
                self.solver.update(Ax=Ax, Px=Px, l=l, u=u)
            return True
        ok = self.raw.update_data_vec(None, l, u) == 0
        return self.raw.update_data_mat(Px, None, Ax, None) == 0 and ok

    def solve(self) -> tuple[int, int, bool, np.ndarray]:
        """Run OSQP; returns ``(status_val, iterations, polished, x)`` (``x`` a copy)."""
        if self.raw is None:
            res = self.solver.solve(raise_error=False)
            self._result = res
            info = res.info
            x = np.array(res.x, dtype=float)
        else:
            self.raw.solve()
            info = self.raw.info
            x = np.array(self.raw.solution.x, dtype=float)
        return int(info.status_val), int(info.iter), int(info.status_polish) == 1, x

    def certificate(self) -> np.ndarray:
        """Primal infeasibility certificate of the last solve."""
        if self.raw is None:
            return np.array(self._result.prim_inf_cert, dtype=float)
        return np.array(self.raw.solution.prim_inf_cert, dtype=float)

    def warm_start(self, x: np.ndarray, y: np.ndarray) -> None:
        self.solver.warm_start(x=x, y=y)


class QPAllocator:
    """Reusable, warm-started bounded allocator (OSQP).

    Solves ``min 1/2 u' W u  s.t.  B u = nu,  lower <= u <= upper`` for a ``B`` that
    changes every call but keeps its shape.  Per call:

    1. The pinv solution is computed (SVD, :data:`PINV_RCOND` cutoff).  Without bounds
       it is returned.  If it violates no bound it is the QP optimum and is returned
       without calling OSQP (fast path).  If it does not reach ``nu`` (``nu`` outside
       the range of a rank-deficient ``B``) no bounded ``u`` can either, so the
       fallback (step 4) is used directly.
    2. Otherwise the pre-built OSQP problem ``P = diag(W)``, ``A = [B; I]`` is updated
       in place: ``B`` occupies a fully dense, fixed part of the CSC pattern and its new
       values are written straight into the CSC data array in that fixed order (no
       sparse matrix is built per call).  Rows of ``B`` are normalised to unit norm
       first (an exact reformulation) because OSQP's equilibration is computed once at
       setup while the row scales of ``B`` drift by orders of magnitude in a rollout.
       OSQP warm starts from its previous solution and polishes: polishing is what
       makes ``B u = nu`` hold to ~1e-14, so ``eps`` (default 1e-5) only has to get the
       active set right; tighter values cost ADMM iterations and buy nothing.
    3. Decision rule.  OSQP "solved" + polished with ``max|B u - nu| <= tol`` after
       clipping is accepted (``"optimal"``).  If the residual is within ``tol`` but
       polishing failed or OSQP stopped early, the point is refined by an exact primal
       active-set method (method ``"active_set"``).  OSQP "primal infeasible" is
       accepted only if its certificate, re-checked exactly (Farkas:
       ``y'(nu - B u) >= gap`` for every bounded ``u``), proves that every bounded ``u``
       misses ``nu`` by more than ``tol``.  Anything else (iteration limit with a large
       residual, unproven certificate, non-finite output) happens near the
       feasibility boundary, where ADMM stalls; then an LP (HiGHS) computes the
       smallest reachable residual and decides, and if that is within ``tol`` the
       active-set method started from the LP vertex returns the QP optimum.  Hence
       ``"infeasible"`` is reported exactly when the smallest bounded residual exceeds
       ``tol``, consistent with :func:`min_feasible_bound`.  A verified infeasibility
       ray is kept and re-checked first on the next call, so a persistently
       infeasible stretch of a rollout skips the main QP altogether.
    4. Infeasible: the bounded weighted least-squares problem (QCAT ``wls_alloc``)
       ``min gamma |W_v (B u - nu)|^2 + u' W u  s.t.  lower <= u <= upper``,
       ``W_v = diag(priorities)``, is solved by an exact active-set method
       warm-started from the previous fallback answer; status ``"infeasible"``.  (An
       OSQP formulation of it was tried first: with ``gamma = 1e6`` it is so
       ill-conditioned that ADMM needed 1000-4000 iterations, i.e. milliseconds, at
       M = 100, and polishing failed in a quarter of the calls.)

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
        :func:`default_priorities` (centre 1, temperature 10, potential 10).
    eps : float, optional
        OSQP ``eps_abs`` and ``eps_rel`` of the main problem (row-normalised).
    tol : float, optional
        Relative equality tolerance, see :data:`DEFAULT_TOL`.
    gamma : float, optional
        Residual weight of the fallback, see :data:`DEFAULT_GAMMA`.
    max_iter : int, optional
        OSQP iteration limit of the main problem.  Beyond it the exact LP/active-set
        path takes over, so it trades ADMM time against (rare) LP calls.
    rcond : float, optional
        pinv singular-value cutoff, see :data:`PINV_RCOND`.

    Notes
    -----
    OSQP is set up lazily, at the first call that needs it, with that call's ``B``
    (its equilibration is then representative), so an allocator whose bounds are
    never active never builds it.  Not thread-safe.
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
    ) -> None:
        for name, val in (("num_outputs", num_outputs), ("num_inputs", num_inputs)):
            if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 1:
                raise ValueError(f"{name} must be a positive int; got {val!r}")
        for name, val in (("eps", eps), ("tol", tol), ("gamma", gamma), ("rcond", rcond)):
            if not (isinstance(val, (int, float)) and np.isfinite(val) and val > 0):
                raise ValueError(f"{name} must be a positive finite float; got {val!r}")
        if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)):
            raise ValueError(f"max_iter must be a positive int; got {max_iter!r}")
        if max_iter < 1:
            raise ValueError(f"max_iter must be a positive int; got {max_iter!r}")
        self.num_outputs = m = int(num_outputs)
        self.num_inputs = k = int(num_inputs)
        if weights is None:
            self.weights = np.ones(k)
            self._dsqrt: np.ndarray | None = None
        else:
            self.weights = _as_positive(weights, "weights", k, "k")
            self._dsqrt = 1.0 / np.sqrt(self.weights)
        if priorities is None:
            self.priorities = default_priorities(m)
        else:
            self.priorities = _as_positive(priorities, "priorities", m, "m")
        self.eps = float(eps)
        self.tol = float(tol)
        self.gamma = float(gamma)
        self.max_iter = int(max_iter)
        self.rcond = float(rcond)
        self._main: _Osqp | None = None
        self._main_warm = False  # the main solver's iterate is a good warm start
        self._ray: np.ndarray | None = None  # last verified infeasibility ray
        # CSC data of A = [B; I]: column j holds B[:, j] then the identity 1; rows of
        # A are the m equality rows then the k bounds.  _Ax_B is a view on the B part.
        self._Ax = np.ones(k * (m + 1))
        self._Ax_B = self._Ax.reshape(k, m + 1)[:, :m]
        self._l = np.empty(m + k)
        self._u = np.empty(m + k)
        # Infeasible fallback: residual weights gamma * priorities^2, last answer.
        self._fb_v = self.gamma * self.priorities**2
        self._fb_u: np.ndarray | None = None

    # ----------------------------------------------------------------- public

    def solve(
        self,
        B: object,
        nu: object,
        lower: object = None,
        upper: object = None,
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

        Returns
        -------
        AllocationResult
            Never raises for infeasible bounds; see the module docstring for statuses.

        Raises
        ------
        ValueError
            Wrong shapes, non-finite ``B``/``nu``, NaN bounds or ``lower > upper``.
        """
        m, k = self.num_outputs, self.num_inputs
        B = _as_matrix(B, shape=(m, k))
        nu = _as_vector(nu, "nu", m, "num_outputs")
        lo, hi = _as_bounds(lower, upper, k)
        tol = _tolerance(self.tol, nu)

        u_p, rank = _pinv_solve(B, nu, self._dsqrt, self.rcond)
        res_p = _residual(B, u_p, nu)
        rank_deficient = rank < m
        if not (np.isfinite(lo).any() or np.isfinite(hi).any()):
            status = "rank_deficient" if rank_deficient else "unconstrained"
            return AllocationResult(u_p, status, res_p, 0, "pinv", res_p <= tol)
        if res_p > tol:
            # nu is outside range(B): no u at all, let alone a bounded one, reaches it.
            return self._solve_fallback(B, nu, lo, hi, u_p, tol, 0)
        if _within(u_p, lo, hi):
            # Bounds inactive at the unconstrained optimum => it is the QP optimum.
            return AllocationResult(u_p, "optimal", res_p, 0, "pinv", True)
        # Rank deficient: aim at the reachable projection of nu so that the equality
        # rows are consistent (a zero row must not meet a tiny nonzero target); every
        # residual bound below then loses at most `slack` = |nu - target|.
        target = B @ u_p if rank_deficient else nu
        slack = float(np.max(np.abs(nu - target)))
        if self._ray is not None:
            if _farkas_residual_bound(B, target, lo, hi, self._ray) - slack > tol:
                # Last call's infeasibility proof still holds: no need for the main QP.
                return self._solve_fallback(B, nu, lo, hi, u_p, tol, 0)
            self._ray = None
        return self._solve_bounded(B, nu, target, slack, lo, hi, u_p, tol)

    # ----------------------------------------------------------------- internals

    def _row_scale(self, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row norms used to normalise ``B`` and a mask of numerically zero rows."""
        s = np.sqrt(np.einsum("ij,ij->i", B, B))
        zero = s <= self.rcond * max(float(s.max()), np.finfo(float).tiny)
        s[zero] = 1.0
        return s, zero

    def _setup_main(self, Bn: np.ndarray) -> None:
        m, k = self.num_outputs, self.num_inputs
        # Zero rows (swarm at rest, all members at the centre) would get an extreme
        # equilibration factor that stays frozen for later calls: use a generic row.
        Bs = Bn.copy()
        Bs[~np.any(Bs, axis=1)] = 1.0 / np.sqrt(k)
        self._Ax_B[...] = Bs.T
        self._main = _Osqp(
            sp.csc_matrix(sp.diags(self.weights)),
            _csc_pattern(m, k, self._Ax),
            self._l,
            self._u,
            eps_abs=self.eps,
            eps_rel=self.eps,
            # Infeasibility is re-verified exactly, so OSQP may stop early on it.
            eps_prim_inf=1e-5,
            eps_dual_inf=1e-5,
            polishing=True,
            polish_refine_iter=5,
            max_iter=self.max_iter,
            check_termination=5,
            warm_starting=True,
        )

    def _solve_bounded(
        self,
        B: np.ndarray,
        nu: np.ndarray,
        target: np.ndarray,
        slack: float,
        lo: np.ndarray,
        hi: np.ndarray,
        u_p: np.ndarray,
        tol: float,
    ) -> AllocationResult:
        m = self.num_outputs
        s, zero = self._row_scale(B)
        Bn = B / s[:, None]
        Bn[zero] = 0.0
        tn = target / s
        tn[zero] = 0.0
        self._l[:m] = tn
        self._u[:m] = tn
        np.maximum(lo, -_OSQP_INF, out=self._l[m:])
        np.minimum(hi, _OSQP_INF, out=self._u[m:])
        if self._main is None:
            self._setup_main(Bn)
            self._main_warm = False
        self._Ax_B[...] = Bn.T
        updated = self._main.update(self._Ax, self._l, self._u)
        if not self._main_warm:
            # After an infeasible solve the ADMM duals diverged: restart from the pinv.
            self._main.warm_start(np.clip(u_p, lo, hi), np.zeros(m + self.num_inputs))
        status, iters, polished, x = self._main.solve()
        finite = bool(np.isfinite(x).all())
        self._main_warm = updated and finite and status == _SOLVED
        if updated and finite:
            u = np.clip(x, lo, hi)
            r = _residual(B, u, nu)
            if r <= tol and status == _SOLVED and polished:
                return AllocationResult(u, "optimal", r, iters, "osqp", True)
            if r <= tol:
                # Feasible, but only to ADMM accuracy (eps) when polishing failed or the
                # iteration limit hit: refine exactly from this point.
                return self._refine(B, nu, lo, hi, u, tol, iters)
            if status in _PRIMAL_INFEASIBLE:
                y = self._main.certificate()[:m] / s
                y[zero] = 0.0
                if _farkas_residual_bound(B, target, lo, hi, y) - slack > tol:
                    self._ray = y
                    return self._solve_fallback(B, nu, lo, hi, u_p, tol, iters)
        return self._decide_by_lp(B, nu, target, slack, lo, hi, u_p, tol, iters)

    def _decide_by_lp(
        self,
        B: np.ndarray,
        nu: np.ndarray,
        target: np.ndarray,
        slack: float,
        lo: np.ndarray,
        hi: np.ndarray,
        u_p: np.ndarray,
        tol: float,
        iters: int,
    ) -> AllocationResult:
        lp = _min_residual_lp(B, target, lo, hi)
        if lp is None:  # pragma: no cover - HiGHS failing on this tiny LP
            result = self._solve_fallback(B, nu, lo, hi, u_p, tol, iters)
            return _replace_status(result, "solver_inaccurate")
        _, u_lp, nit, ray = lp
        iters += nit
        if _residual(B, u_lp, nu) > tol:
            if _farkas_residual_bound(B, target, lo, hi, ray) - slack > tol:
                self._ray = ray
            return self._solve_fallback(B, nu, lo, hi, u_p, tol, iters)
        return self._refine(B, nu, lo, hi, u_lp, tol, iters)

    def _refine(
        self,
        B: np.ndarray,
        nu: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        u0: np.ndarray,
        tol: float,
        iters: int,
    ) -> AllocationResult:
        """Exact QP optimum from a bounded ``u0`` with ``B u0 ~= nu`` (active set)."""
        k = self.num_inputs
        # Snap near-active components onto their bounds (OSQP leaves them ~eps inside)
        # so the initial working set is right; u0 moves by at most that much.
        snap = 1e-9 * max(1.0, float(np.max(np.abs(u0))))
        u0 = np.where(u0 - lo <= snap, lo, np.where(hi - u0 <= snap, hi, u0))
        u, converged, it, at_lo, at_hi = _active_set(
            B, self.weights, lo, hi, u0, max_iter=3 * k + 50
        )
        iters += it
        if converged:
            # Optimal for the target B u0 (within tol of nu); move onto nu itself if the
            # same working set allows it.
            cand = _retarget(B, nu, self.weights, lo, hi, u, at_lo, at_hi)
            if cand is not None and _residual(B, cand, nu) < _residual(B, u, nu):
                u = cand
        u = np.clip(u, lo, hi)
        r = _residual(B, u, nu)
        if r > tol:  # pragma: no cover - the active set keeps B u = B u0 to rounding
            u, r = u0, _residual(B, u0, nu)
        status = "optimal" if converged else "solver_inaccurate"
        return AllocationResult(u, status, r, iters, "active_set", r <= tol)

    def _solve_fallback(
        self,
        B: np.ndarray,
        nu: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        u_p: np.ndarray,
        tol: float,
        iters: int,
    ) -> AllocationResult:
        # Warm start from the previous fallback answer: in a saturated stretch of a
        # rollout the active bounds barely change, so a few iterations suffice.
        u0 = u_p if self._fb_u is None else self._fb_u
        # An unconverged WLS answer (iteration cap) is still a bounded best effort.
        u, _, it = _wls_active_set(
            B, nu, self.weights, self._fb_v, lo, hi, u0, max_iter=3 * self.num_inputs + 50
        )
        iters += it
        method = "wls"
        if not np.isfinite(u).all():  # pragma: no cover - only with absurd data scales
            u, method = u_p, "clip"
        u = np.clip(u, lo, hi)
        self._fb_u = u.copy()  # the caller may modify the returned array
        r = _residual(B, u, nu)
        # Infeasibility was established before getting here, so r <= tol should not
        # happen; if it does, do not claim infeasibility.
        status = "infeasible" if r > tol else "solver_inaccurate"
        return AllocationResult(u, status, r, iters, method, r <= tol)


def _csc_pattern(m: int, k: int, data: np.ndarray) -> sp.csc_matrix:
    """CSC matrix ``[B; I]`` of shape ``(m + k, k)`` with a fully dense ``B`` block.

    Column ``j`` holds rows ``0..m-1`` (``B[:, j]``) then row ``m + j`` (the identity),
    so ``data.reshape(k, m + 1)[:, :m]`` is ``B.T``: the fixed update order.
    """
    rows = np.empty((k, m + 1), dtype=np.int64)
    rows[:, :m] = np.arange(m)
    rows[:, m] = m + np.arange(k)
    indptr = np.arange(k + 1) * (m + 1)
    return sp.csc_matrix((data.copy(), rows.ravel(), indptr), shape=(m + k, k))


def _replace_status(result: AllocationResult, status: str) -> AllocationResult:
    return AllocationResult(
        result.u, status, result.residual, result.iterations, result.method, result.feasible
    )


# --------------------------------------------------------------------------- functional API


def allocate(
    B: object,
    nu: object,
    *,
    lower: object = None,
    upper: object = None,
    weights: object = None,
    method: str = "qp",
) -> AllocationResult:
    """Find ``u`` with ``B u = nu`` (one-shot; use :class:`QPAllocator` in a loop).

    Parameters
    ----------
    B : array_like, shape (m, k)
        Effectiveness matrix (``m = n + 2`` virtual inputs, ``k = n * M`` forces).
    nu : array_like, shape (m,)
        Virtual input.
    lower, upper : float or array_like of shape (k,), optional
        Bounds on ``u``; only with ``method="qp"``.
    weights : array_like, shape (k,), optional
        Positive diagonal of ``W`` (effort weights); default ones.
    method : {"qp", "pinv"}
        ``"pinv"``: weighted pseudo-inverse ``W^-1 B' (B W^-1 B')^-1 nu`` (SVD, robust
        to rank loss).  ``"qp"``: ``min 1/2 u'Wu s.t. B u = nu, lower <= u <= upper``
        (OSQP via a temporary :class:`QPAllocator`; equals pinv without bounds).

    Returns
    -------
    AllocationResult

    Raises
    ------
    ValueError
        Unknown ``method``; wrong shapes or non-finite ``B``/``nu``/``weights``; NaN
        bounds; ``lower > upper``; non-positive weights; bounds with ``"pinv"``.
    """
    _check_method(method)
    B = _as_matrix(B)
    m, k = B.shape
    nu = _as_vector(nu, "nu", m)
    if weights is not None:
        weights = _as_positive(weights, "weights", k, "k")
    if method == "pinv":
        if lower is not None or upper is not None:
            raise ValueError(
                "lower/upper are not supported with method='pinv' (it ignores bounds); "
                "use method='qp'"
            )
        dsqrt = None if weights is None else 1.0 / np.sqrt(weights)
        u, rank = _pinv_solve(B, nu, dsqrt, PINV_RCOND)
        r = _residual(B, u, nu)
        status = "rank_deficient" if rank < m else "unconstrained"
        return AllocationResult(u, status, r, 0, "pinv", r <= _tolerance(DEFAULT_TOL, nu))
    return QPAllocator(m, k, weights=weights).solve(B, nu, lower, upper)
