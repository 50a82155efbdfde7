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
from scipy.linalg import lapack
from scipy.optimize import linprog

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

#: Valid ``method`` arguments of :func:`allocate`.
METHODS: tuple[str, ...] = ("qp", "pinv")
#: All values :attr:`AllocationResult.status` can take.
STATUSES: tuple[str, ...] = (
    "optimal",
    "unconstrained",
    "rank_deficient",
    "infeasible",
    "solver_inaccurate",
)
#: Relative singular-value cutoff of the pseudo-inverse (``s < rcond * s_max`` dropped).
PINV_RCOND: float = 1e-9
#: Relative equality tolerance: ``max|B u - nu| <= tol * max(1, max|nu|)``.
DEFAULT_TOL: float = 1e-6
#: Weight of the (prioritised) residual against the effort in the infeasible fallback.
DEFAULT_GAMMA: float = 1e6

_SOLVED = osqp.SolverStatus.OSQP_SOLVED
_PRIMAL_INFEASIBLE = (
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE,
)
# osqp's OSQP_INFTY: bounds beyond it are "no bound" (the public wrapper clamps to it).
_OSQP_INF = 1e30
# HiGHS tolerances: tighter than the defaults (1e-7) so that min_feasible_bound is
# accurate well inside the 1e-6 relative margin the QP feasibility test relies on.
# Presolve only costs time (~0.2-0.3 ms of the ~1.2 ms linprog call) on these tiny LPs.
_HIGHS_OPTIONS = {
    "primal_feasibility_tolerance": 1e-10,
    "dual_feasibility_tolerance": 1e-10,
    "presolve": False,
}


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


def _as_matrix(B: object, name: str = "B", shape: tuple[int, int] | None = None) -> np.ndarray:
    expected = "(m, k)" if shape is None else f"(num_outputs, num_inputs) = {shape}"
    try:
        arr = np.asarray(B, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real 2-D array of shape {expected}") from exc
    if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ValueError(f"{name} must be a 2-D array of shape {expected}; got shape {arr.shape}")
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name} must have shape {expected}; got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite (it contains NaN or inf)")
    return arr


def _as_vector(x: object, name: str, size: int, what: str = "m") -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real array of shape ({what},) = ({size},)") from exc
    if arr.shape != (size,):
        raise ValueError(f"{name} must have shape ({what},) = ({size},); got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite (it contains NaN or inf)")
    return arr


def _as_positive(x: object, name: str, size: int, what: str) -> np.ndarray:
    arr = _as_vector(x, name, size, what)
    if not (arr > 0).all():
        raise ValueError(f"{name} must be strictly positive; got min {arr.min()!r}")
    return arr


def _as_bound(x: object, name: str, k: int, default: float) -> np.ndarray:
    if x is None:
        return np.full(k, default)
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a scalar or an array of shape (k,) = ({k},)") from exc
    if arr.ndim == 0:
        value = float(arr)
        if value != value or value == -default:
            raise ValueError(_bound_message(name, default))
        return np.full(k, value)
    if arr.shape != (k,):
        raise ValueError(
            f"{name} must be a scalar or an array of shape (k,) = ({k},); got shape {arr.shape}"
        )
    if np.isnan(arr).any() or (arr == -default).any():
        raise ValueError(_bound_message(name, default))
    return arr


def _bound_message(name: str, default: float) -> str:
    # lower = +inf (or upper = -inf) admits no u at all: a caller bug, not infeasibility.
    return f"{name} must not contain NaN or {-default} (use {default} for 'no bound')"


def _as_bounds(lower: object, upper: object, k: int) -> tuple[np.ndarray, np.ndarray]:
    lo = _as_bound(lower, "lower", k, -np.inf)
    hi = _as_bound(upper, "upper", k, np.inf)
    if (lo > hi).any():
        i = int(np.flatnonzero(lo > hi)[0])
        raise ValueError(
            f"lower must be <= upper elementwise; lower[{i}] = {lo[i]!r} > upper[{i}] = {hi[i]!r}"
        )
    return lo, hi


def _check_method(method: str) -> None:
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}; got {method!r}")


# --------------------------------------------------------------------------- numerics


def _tolerance(tol: float, nu: np.ndarray) -> float:
    return tol * max(1.0, float(np.max(np.abs(nu))))


def _residual(B: np.ndarray, u: np.ndarray, nu: np.ndarray) -> float:
    return float(np.max(np.abs(B @ u - nu)))


def _pinv_solve(
    B: np.ndarray, nu: np.ndarray, dsqrt: np.ndarray | None, rcond: float
) -> tuple[np.ndarray, int]:
    """Weighted minimum-norm least-squares solution via SVD.

    Parameters
    ----------
    B : numpy.ndarray, shape (m, k)
    nu : numpy.ndarray, shape (m,)
    dsqrt : numpy.ndarray, shape (k,), or None
        ``W^-1/2`` diagonal (None for ``W = I``).
    rcond : float
        Singular values below ``rcond * s_max`` of ``B W^-1/2`` are dropped.

    Returns
    -------
    u : numpy.ndarray, shape (k,)
    rank : int
        Number of singular values kept.
    """
    Bs = B if dsqrt is None else B * dsqrt
    # LAPACK directly on the tall (k, m) transpose: ~4x less overhead than numpy.linalg.svd
    # for these tiny matrices.  Bs' = U S V'  =>  pinv(Bs) = U S^-1 V'.
    U, s, Vt, info = lapack.dgesdd(Bs.T, full_matrices=0)
    if info != 0:  # pragma: no cover - LAPACK convergence failure is exceedingly rare
        Ub, s, Vtb = np.linalg.svd(Bs, full_matrices=False)
        U, Vt = Vtb.T, Ub.T
    if s.size == 0 or s[0] <= 0.0:
        return np.zeros(B.shape[1]), 0
    rank = int(np.count_nonzero(s > rcond * s[0]))
    z = U[:, :rank] @ ((Vt[:rank] @ nu) / s[:rank])
    return (z if dsqrt is None else dsqrt * z), rank


def _within(u: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    return bool(np.all(u >= lo) and np.all(u <= hi))


def _farkas_residual_bound(
    B: np.ndarray, nu: np.ndarray, lo: np.ndarray, hi: np.ndarray, y: np.ndarray
) -> float:
    """Lower bound on ``min_{lo<=u<=hi} max|B u - nu|`` certified by the dual ray ``y``.

    For any ``u`` in the box, ``y'(nu - B u) >= y'nu - sum_k max(c_k lo_k, c_k hi_k)``
    with ``c = B'y``, so ``max|B u - nu| >= gap / ||y||_1``.  Both signs of ``y`` are
    tried.  Returns ``-inf`` when the ray proves nothing.
    """
    norm = float(np.sum(np.abs(y)))
    if not np.isfinite(norm) or norm == 0.0:
        return -np.inf
    best = -np.inf
    for yy in (y, -y):
        c = B.T @ yy
        pos, neg = c > 0, c < 0
        if np.isinf(hi[pos]).any() or np.isinf(lo[neg]).any():
            continue
        support = float(c[pos] @ hi[pos] + c[neg] @ lo[neg])
        best = max(best, (float(nu @ yy) - support) / norm)
    return best


def _min_residual_lp(
    B: np.ndarray, nu: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> tuple[float, np.ndarray, int, np.ndarray] | None:
    """``min_{lo<=u<=hi} max|B u - nu|`` by HiGHS; None if HiGHS fails.

    Returns
    -------
    rho : float
        Smallest reachable residual (of the clipped minimiser).
    u : numpy.ndarray, shape (k,)
        A minimiser (an LP vertex), clipped to the box.
    nit : int
        Simplex iterations.
    ray : numpy.ndarray, shape (m,)
        Dual direction (from the LP marginals): a Farkas ray when ``rho > 0``.
    """
    m, k = B.shape
    ones = np.ones((m, 1))
    A_ub = np.block([[B, -ones], [-B, -ones]])
    b_ub = np.concatenate([nu, -nu])
    c = np.zeros(k + 1)
    c[-1] = 1.0
    bounds = np.empty((k + 1, 2))
    bounds[:k, 0], bounds[:k, 1] = lo, hi
    bounds[k] = (0.0, np.inf)
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs", options=_HIGHS_OPTIONS)
    if res.status != 0 or res.x is None or not np.isfinite(res.x).all():
        return None
    u = np.clip(res.x[:k], lo, hi)
    marg = np.asarray(res.ineqlin.marginals, dtype=float)
    return _residual(B, u, nu), u, int(res.nit), marg[:m] - marg[m:]


def _eqp(Bf: np.ndarray, dsqrt: np.ndarray, rhs: np.ndarray, rcond: float) -> np.ndarray:
    """``min 1/2 x' D^-1 x  s.t.  Bf x = rhs`` (least squares if inconsistent), via SVD.

    Parameters
    ----------
    Bf : numpy.ndarray, shape (m, f)
    dsqrt : numpy.ndarray, shape (f,)
        ``D^1/2`` (``D = W^-1`` restricted to the free inputs).
    rhs : numpy.ndarray, shape (m,)
    rcond : float
        Relative singular-value cutoff.

    Returns
    -------
    numpy.ndarray, shape (f,)
    """
    if Bf.shape[1] == 0:
        return np.zeros(0)
    x, _ = _pinv_solve(Bf, rhs, dsqrt, rcond)
    return x


def _null_step(
    Bf: np.ndarray, dsqrt: np.ndarray, uf: np.ndarray, rcond: float
) -> tuple[np.ndarray, np.ndarray]:
    """Best step ``p`` with ``Bf p = 0`` for ``min 1/2 (uf + p)' D^-1 (uf + p)``.

    Working in the null space (rather than re-solving ``Bf x = rhs``) keeps rounding
    out of the direction: with as many free inputs as rows the step is exactly zero,
    so a rounding-sized step can never add a bound that breaks linear independence.

    Returns
    -------
    p : numpy.ndarray, shape (f,)
    lam : numpy.ndarray, shape (m,)
        Equality multipliers at ``uf + p`` (minimum norm): ``uf + p = D Bf' lam``.
    """
    m = Bf.shape[0]
    if Bf.shape[1] == 0:
        return np.zeros(0), np.zeros(m)
    z = uf / dsqrt
    U, s, Vt, info = lapack.dgesdd((Bf * dsqrt).T, full_matrices=0)
    if info != 0 or s.size == 0 or s[0] <= 0.0:  # pragma: no cover - degenerate
        return -uf, np.zeros(m)
    r = int(np.count_nonzero(s > rcond * s[0]))
    c = U[:, :r].T @ z
    p = dsqrt * (U[:, :r] @ c - z)
    return p, Vt[:r].T @ (c / s[:r])


def _initial_working_set(
    Bs: np.ndarray, u: np.ndarray, lo: np.ndarray, hi: np.ndarray, rcond: float
) -> tuple[np.ndarray, np.ndarray]:
    """Working set = bounds active at ``u``, minus a few so the free columns keep rank.

    The primal active-set method needs linearly independent working constraints, i.e.
    the free columns of ``Bs = B W^-1/2`` must span what all columns span.  Columns are
    freed greedily (largest component outside the current span), at most ``m`` of them.
    """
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


def _active_set(
    B: np.ndarray,
    w: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    u0: np.ndarray,
    max_iter: int,
) -> tuple[np.ndarray, bool, int, np.ndarray, np.ndarray]:
    """Primal active-set method for ``min 1/2 u'Wu s.t. B u = B u0, lo <= u <= hi``.

    ``u0`` must lie in the box; all steps lie in the null space of ``B``, so the
    iterates keep ``B u = B u0`` and stay feasible.  The initial working set is the set of
    bounds active at ``u0`` reduced to linearly independent constraints, so every
    equality-constrained subproblem is solvable.  It is exact (no tolerance beyond
    rounding), which is what OSQP lacks near the feasibility boundary.  After a run of
    degenerate (zero-length) steps it switches to least-index (Bland) choices to avoid
    cycling, and a long run stops it (not converged; ``u`` is still feasible).

    Returns
    -------
    u : numpy.ndarray, shape (k,)
    converged : bool
        True when the KKT conditions hold.
    iterations : int
    at_lo, at_hi : numpy.ndarray of bool, shape (k,)
        Final working set.
    """
    dsqrt = 1.0 / np.sqrt(w)
    u = u0.copy()
    at_lo, at_hi = _initial_working_set(B * dsqrt, u, lo, hi, PINV_RCOND)
    scale = max(1.0, float(np.max(np.abs(u))))
    m = B.shape[0]
    degenerate = 0
    for it in range(1, max_iter + 1):
        bland = degenerate > 10
        if degenerate > 4 * m + 20:
            # Stuck at a degenerate vertex (no working set with valid multipliers was
            # found among the recent ones): u is feasible and (numerically) stationary.
            return u, False, it, at_lo, at_hi
        free = ~(at_lo | at_hi)
        p, lam = _null_step(B[:, free], dsqrt[free], u[free], PINV_RCOND)
        moved = np.max(np.abs(p), initial=0.0) > 1e-13 * scale
        if moved:
            jloc, alpha = _ratio_test(u[free], p, lo[free], hi[free], bland)
            u[free] += alpha * p
            degenerate = degenerate + 1 if alpha * np.max(np.abs(p)) <= 1e-13 * scale else 0
            if alpha < 1.0:
                _block(np.flatnonzero(free)[jloc], p[jloc] > 0, u, lo, hi, at_lo, at_hi)
                continue
        # At the working-set optimum (lam belongs to it): check the bound multipliers.
        g = B.T @ lam - w * u  # > 0 pushes u up: must be held by an upper bound
        mu_tol = 1e-10 * max(1.0, float(np.max(np.abs(w * u))))
        j = _worst_multiplier(g, at_lo, at_hi, mu_tol, bland)
        if j < 0:
            return u, True, it, at_lo, at_hi
        at_lo[j] = at_hi[j] = False
        degenerate += 0 if moved else 1
    return u, False, max_iter, at_lo, at_hi


def _ratio_test(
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


def _block(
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


def _worst_multiplier(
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


def _wls_active_set(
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
            jloc, alpha = _ratio_test(u[free], p, lo[free], hi[free], False)
            u[free] += alpha * p
            if alpha < 1.0:
                _block(np.flatnonzero(free)[jloc], p[jloc] > 0, u, lo, hi, at_lo, at_hi)
                continue
        pull = B.T @ (v * (B @ u - nu))
        g = w * u + pull  # objective gradient
        gscale = max(float(np.max(np.abs(w * u))), float(np.max(np.abs(pull))))
        j = _worst_multiplier(-g, at_lo, at_hi, 1e-9 * gscale, False)
        if j < 0:
            return u, True, it
        at_lo[j] = at_hi[j] = False
    return u, False, max_iter


def _retarget(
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
    cand[free] = _eqp(B[:, free], 1.0 / np.sqrt(w[free]), rhs, PINV_RCOND)
    return cand if _within(cand, lo, hi) else None


# --------------------------------------------------------------------------- min bound


def min_feasible_allocation(B: object, nu: object) -> tuple[float, np.ndarray | None]:
    """Least infinity-norm allocation: ``min t  s.t.  B u = nu,  -t <= u_k <= t``.

    Solved with HiGHS (``scipy.optimize.linprog``) in the scaled form
    ``max s  s.t.  B w = s nu,  -1 <= w <= 1,  s >= 0`` (then ``t = 1/s``, ``u = w/s``),
    which has only box bounds and ``m`` equality rows, so it is small and exact for any
    number of members.

    Parameters
    ----------
    B : array_like, shape (m, k)
        Effectiveness matrix.
    nu : array_like, shape (m,)
        Virtual input.

    Returns
    -------
    t : float
        Smallest symmetric bound that admits ``B u = nu``: 0 for ``nu = 0`` and
        ``inf`` when ``nu`` is not in the range of ``B``.
    u : numpy.ndarray, shape (k,), or None
        A minimiser (``max|u| = t``); None when ``t`` is infinite.

    Raises
    ------
    ValueError
        Malformed ``B`` or ``nu``.
    RuntimeError
        HiGHS failed (should not happen: the LP is always feasible and bounded).
    """
    B = _as_matrix(B)
    m, k = B.shape
    nu = _as_vector(nu, "nu", m)
    if not np.any(nu):
        return 0.0, np.zeros(k)
    # Range test consistent with the allocator: nu outside range(B) (pinv cutoff) => inf.
    u_ls, rank = _pinv_solve(B, nu, None, PINV_RCOND)
    if _residual(B, u_ls, nu) > _tolerance(DEFAULT_TOL, nu):
        return np.inf, None
    # Like the allocator, aim at the reachable projection of nu when B lost rank, so
    # that a rounding-sized inconsistency cannot make the LP infeasible.
    target = B @ u_ls if rank < m else nu
    c = np.zeros(k + 1)
    c[-1] = -1.0
    A_eq = np.hstack([B, -target[:, None]])
    bounds = np.empty((k + 1, 2))
    bounds[:k] = (-1.0, 1.0)
    bounds[k] = (0.0, np.inf)
    res = linprog(
        c, A_eq=A_eq, b_eq=np.zeros(m), bounds=bounds, method="highs", options=_HIGHS_OPTIONS
    )
    if res.status != 0 or res.x is None:
        raise RuntimeError(f"HiGHS failed on the min-feasible-bound LP: {res.message}")
    s = float(res.x[-1])
    if s <= 0.0:
        return np.inf, None
    t = 1.0 / s
    return t, np.clip(res.x[:k] / s, -t, t)


def min_feasible_bound(B: object, nu: object) -> float:
    """Smallest ``b`` such that some ``u`` with ``|u_k| <= b`` satisfies ``B u = nu``.

    The value of the LP ``min t  s.t.  B u = nu,  -t <= u_k <= t``; see
    :func:`min_feasible_allocation`.

    Parameters
    ----------
    B : array_like, shape (m, k)
    nu : array_like, shape (m,)

    Returns
    -------
    float
        0 for ``nu = 0``; ``inf`` when ``nu`` is not in the range of ``B``.
    """
    return min_feasible_allocation(B, nu)[0]


# --------------------------------------------------------------------------- allocator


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
