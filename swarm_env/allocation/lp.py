"""Linear programs of the allocation (HiGHS through ``scipy.optimize.linprog``).

* :func:`min_feasible_allocation` / :func:`min_feasible_bound`: the least infinity-norm
  allocation ``min t s.t. B u = nu, |u_k| <= t``, i.e. the smallest symmetric bound for
  which (33) is feasible.
* :func:`min_residual_lp`: the smallest residual ``max|B u - nu|`` reachable within a
  box (and inequality rows), with a dual ray that proves it; it decides feasibility
  where ADMM stalls.
* :func:`least_violation`: a point of the box that satisfies inequality rows (and,
  optionally, some equality rows) or, when none does, violates them least.
* :func:`farkas_residual_bound`: the lower bound on the reachable residual that a dual
  ray certifies, re-checked exactly before a step is declared infeasible.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog

from swarm_env.allocation.checks import as_matrix, as_vector
from swarm_env.allocation.pinv import pinv_solve, residual, tolerance
from swarm_env.allocation.result import DEFAULT_TOL, PINV_RCOND
from swarm_env.errors import SolverError

__all__ = [
    "farkas_residual_bound",
    "least_violation",
    "min_feasible_allocation",
    "min_feasible_bound",
    "min_residual_lp",
]

# HiGHS tolerances: tighter than the defaults (1e-7) so that min_feasible_bound is
# accurate well inside the 1e-6 relative margin the QP feasibility test relies on.
# Presolve only costs time (~0.2-0.3 ms of the ~1.2 ms linprog call) on these tiny LPs.
_HIGHS_OPTIONS = {
    "primal_feasibility_tolerance": 1e-10,
    "dual_feasibility_tolerance": 1e-10,
    "presolve": False,
}


def farkas_residual_bound(
    B: np.ndarray, nu: np.ndarray, lo: np.ndarray, hi: np.ndarray, y: np.ndarray
) -> float:
    """Lower bound on ``min_{lo<=u<=hi} max|B u - nu|`` certified by the dual ray ``y``.

    For any ``u`` in the box, ``y'(nu - B u) >= y'nu - sum_k max(c_k lo_k, c_k hi_k)``
    with ``c = B'y``, so ``max|B u - nu| >= gap / ||y||_1``.  Both signs of ``y`` are
    tried.  Returns ``-inf`` when the ray proves nothing.  (Inequality rows only shrink
    the feasible set, so a bound proven for the box alone holds with them too.)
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


def _box(lo: np.ndarray, hi: np.ndarray, extra: int) -> np.ndarray:
    k = lo.shape[0]
    bounds = np.empty((k + extra, 2))
    bounds[:k, 0], bounds[:k, 1] = lo, hi
    bounds[k:] = (0.0, np.inf)
    return bounds


def min_residual_lp(
    B: np.ndarray,
    nu: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    G: np.ndarray | None = None,
    h: np.ndarray | None = None,
) -> tuple[float, np.ndarray, int, np.ndarray] | None:
    """``min max|B u - nu|`` over ``lo <= u <= hi`` (and ``G u <= h``); None if HiGHS fails.

    Returns
    -------
    rho : float
        Smallest reachable residual (of the clipped minimiser).
    u : numpy.ndarray, shape (k,)
        A minimiser (an LP vertex), clipped to the box.
    nit : int
        Simplex iterations.
    ray : numpy.ndarray, shape (m,)
        Dual direction of the equality rows (from the LP marginals): a Farkas ray of
        the box alone when ``rho > 0`` and no row is active.
    """
    m, k = B.shape
    ones = np.ones((m, 1))
    A_ub = np.block([[B, -ones], [-B, -ones]])
    b_ub = np.concatenate([nu, -nu])
    if G is not None:
        A_ub = np.vstack([A_ub, np.hstack([G, np.zeros((G.shape[0], 1))])])
        b_ub = np.concatenate([b_ub, h])
    c = np.zeros(k + 1)
    c[-1] = 1.0
    res = linprog(
        c, A_ub=A_ub, b_ub=b_ub, bounds=_box(lo, hi, 1), method="highs", options=_HIGHS_OPTIONS
    )
    if res.status != 0 or res.x is None or not np.isfinite(res.x).all():
        return None
    u = np.clip(res.x[:k], lo, hi)
    marg = np.asarray(res.ineqlin.marginals, dtype=float)
    return residual(B, u, nu), u, int(res.nit), marg[:m] - marg[m : 2 * m]


def least_violation(
    G: np.ndarray,
    h: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    E: np.ndarray | None = None,
    e: np.ndarray | None = None,
) -> tuple[float, np.ndarray, int] | None:
    """``min t`` s.t. ``G u <= h + t``, ``lo <= u <= hi``, ``t >= 0`` (and ``E u = e``).

    Returns ``(t, u, nit)``: ``t = 0`` when a point of the box satisfies every row, else
    the least uniform relaxation of the rows that does; None if HiGHS fails or the
    equality rows cannot hold within the box.
    """
    r, k = G.shape
    A_ub = np.hstack([G, -np.ones((r, 1))])
    c = np.zeros(k + 1)
    c[-1] = 1.0
    A_eq = None if E is None else np.hstack([E, np.zeros((E.shape[0], 1))])
    res = linprog(
        c,
        A_ub=A_ub,
        b_ub=h,
        A_eq=A_eq,
        b_eq=e,
        bounds=_box(lo, hi, 1),
        method="highs",
        options=_HIGHS_OPTIONS,
    )
    if res.status != 0 or res.x is None or not np.isfinite(res.x).all():
        return None
    return max(0.0, float(res.x[-1])), np.clip(res.x[:k], lo, hi), int(res.nit)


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
    InvalidValueError
        Malformed ``B`` or ``nu`` (a ``ValueError``).
    SolverError
        HiGHS failed (should not happen: the LP is always feasible and bounded).
    """
    B = as_matrix(B)
    m, k = B.shape
    nu = as_vector(nu, "nu", m)
    if not np.any(nu):
        return 0.0, np.zeros(k)
    # Range test consistent with the allocator: nu outside range(B) (pinv cutoff) => inf.
    u_ls, rank = pinv_solve(B, nu, None, PINV_RCOND)
    if residual(B, u_ls, nu) > tolerance(DEFAULT_TOL, nu):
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
        raise SolverError(f"HiGHS failed on the min-feasible-bound LP: {res.message}")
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
