"""Exact pieces behind :mod:`swarm_env.allocation`: argument checks, the SVD
pseudo-inverse, the least infinity-norm LP (HiGHS) and the exact active-set solvers
that finish the QP near the feasibility boundary and solve the bounded weighted
least-squares fallback. No OSQP here; :mod:`swarm_env.allocation` is the public API.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack
from scipy.optimize import linprog

#: Relative singular-value cutoff of the pseudo-inverse (``s < rcond * s_max`` dropped).
PINV_RCOND: float = 1e-9
#: Relative equality tolerance: ``max|B u - nu| <= tol * max(1, max|nu|)``.
DEFAULT_TOL: float = 1e-6
#: Valid ``method`` arguments of :func:`swarm_env.allocation.allocate`.
METHODS: tuple[str, ...] = ("qp", "pinv")
# HiGHS tolerances: tighter than the defaults (1e-7) so that min_feasible_bound is
# accurate well inside the 1e-6 relative margin the QP feasibility test relies on.
# Presolve only costs time (~0.2-0.3 ms of the ~1.2 ms linprog call) on these tiny LPs.
_HIGHS_OPTIONS = {
    "primal_feasibility_tolerance": 1e-10,
    "dual_feasibility_tolerance": 1e-10,
    "presolve": False,
}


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
