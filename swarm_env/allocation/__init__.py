"""Control allocation: per-member forces ``u`` that realise the virtual inputs ``nu``.

The swarm controller asks for a virtual input ``nu`` (length ``m = n + 2``: centre
acceleration (n), temperature rate, second derivative of the potential) and the
allocation looks for stacked member forces ``u`` (length ``k = n * M``, member-major)
with ``B u = nu``, where ``B`` (shape ``(m, k)``) is the effectiveness matrix.  The
temperature row of ``B`` vanishes when the swarm is at rest (or all velocities are
equal and ``wtil`` is proportional to ``wbar``) and the potential row when all members
sit at the centre, so ``B`` can lose rank.  This package knows nothing of swarms beyond
that: bounds are bounds and inequality rows are rows.

``"pinv"`` (:mod:`.pinv`)
    Weighted minimum-norm solution ``u = W^-1 B' (B W^-1 B')^-1 nu``, computed with an
    SVD of ``B W^-1/2``.  Singular values below ``rcond * s_max`` (:data:`PINV_RCOND`)
    are dropped, so a rank-deficient ``B`` never causes a division by zero: the answer
    is then the minimum-norm least-squares solution.  ``pinv`` ignores bounds, so
    passing bounds with ``method="pinv"`` raises ``ValueError``.
``"qp"`` (:mod:`.qp`)
    ``min 1/2 u' W u  s.t.  B u = nu,  lower <= u <= upper,  G u <= h`` by
    :class:`QPAllocator`: the pinv fast path when nothing is active, the previous active
    set solved exactly when it still fits, the box-bounded problem by its dual
    (:mod:`.dual`), OSQP (:mod:`.osqp_problem`), HiGHS LPs (:mod:`.lp`) and an exact
    active-set method (:mod:`.active_set`) for dense rows, one elastic QP
    (:mod:`.elastic`, PIQP) for sparse ones, and the relaxation by priority
    (:mod:`.fallback`) when no ``u`` meets ``B u = nu``.

The optional rows ``G u <= h`` are hard inequality constraints of the same QP (the swarm
layer uses them for pairwise collision barriers, :mod:`swarm_env.core.safety`).  When
they conflict with ``B u = nu``, the rows and the highest-priority rows of ``B u = nu``
(the centre by default) win.

Status values (:attr:`AllocationResult.status`)
-----------------------------------------------
``"optimal"``
    ``B u = nu`` holds to the tolerance, the bounds and rows hold; ``u`` minimises
    ``u' W u`` among such inputs (the QP optimum, possibly via the pinv fast path).
``"unconstrained"``
    pinv solution of a full-rank problem without bounds (``B u = nu`` exactly).
``"rank_deficient"``
    pinv solution where ``B`` lost row rank (a singular value was dropped, or fewer
    inputs than rows): the minimum-norm least-squares answer.  ``residual`` tells
    whether ``nu`` was in the range of ``B`` (then ``B u = nu`` still holds and
    ``feasible`` is True).  Only without bounds and rows.
``"infeasible"``
    No ``u`` within the bounds meets ``B u = nu`` to the tolerance (bounds too tight,
    or ``nu`` outside the range of ``B``).  The returned ``u`` is the bounded
    relaxed answer: the rows held where the box allows (else their largest excess the
    least possible), the centre rows exact where possible, the temperature and potential
    rows in least squares under them.
``"overridden"``
    The bounds alone would allow ``B u = nu``, but not together with the rows ``G u <=
    h``: the rows hold, the highest-priority rows of ``B u = nu`` are met exactly when
    possible and the others in weighted least squares.
``"solver_inaccurate"``
    Every exact path failed to certify optimality and the best bounded answer is
    returned; check ``feasible`` / ``residual``.  Not observed in the tests and
    benchmarks, but never an exception.

In every status ``u`` is finite, and whenever bounds were given they hold exactly (the
answer is clipped to ``[lower, upper]``; the reported ``residual`` is that of the clipped
``u``).  Rows hold to rounding unless no bounded ``u`` satisfies them all, which
:attr:`AllocationResult.inequality_violation` reports.  The allocation never raises for
infeasible problems; it raises ``ValueError`` (:class:`~swarm_env.errors.InvalidValueError`)
only for malformed inputs.

The tolerance is ``tol * max(1, max|nu|)`` on ``max|B u - nu|`` (``tol = 1e-6`` by
default, :data:`DEFAULT_TOL`).  A bounded problem is reported ``"optimal"`` exactly when
the smallest residual reachable within the bounds is below it, so the QP status agrees
with :func:`min_feasible_bound`: for ``-b <= u <= b`` it is ``"optimal"`` when
``b >= min_feasible_bound(B, nu)`` and ``"infeasible"`` when ``b`` is clearly below.
"""

from __future__ import annotations

import numpy as np

from swarm_env.allocation.checks import as_matrix, as_positive, as_vector, check_method
from swarm_env.allocation.lp import min_feasible_allocation, min_feasible_bound
from swarm_env.allocation.osqp_problem import OsqpProblem
from swarm_env.allocation.pinv import pinv_solve, residual, tolerance
from swarm_env.allocation.qp import QPAllocator
from swarm_env.allocation.result import (
    DEFAULT_GAMMA,
    DEFAULT_TOL,
    METHODS,
    PINV_RCOND,
    STATUSES,
    AllocationResult,
    default_priorities,
)
from swarm_env.errors import InvalidValueError

__all__ = [
    "DEFAULT_GAMMA",
    "DEFAULT_TOL",
    "METHODS",
    "PINV_RCOND",
    "STATUSES",
    "AllocationResult",
    "OsqpProblem",
    "QPAllocator",
    "allocate",
    "default_priorities",
    "min_feasible_allocation",
    "min_feasible_bound",
]


def allocate(
    B: object,
    nu: object,
    *,
    lower: object = None,
    upper: object = None,
    weights: object = None,
    method: str = "qp",
    G: object = None,
    h: object = None,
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
        to rank loss).  ``"qp"``: ``min 1/2 u'Wu s.t. B u = nu, lower <= u <= upper,
        G u <= h`` (via a temporary :class:`QPAllocator`; equals pinv without bounds).
    G, h : array_like of shape (r, k) and (r,), optional
        Hard inequality rows ``G u <= h``; only with ``method="qp"``.

    Returns
    -------
    AllocationResult

    Raises
    ------
    InvalidValueError
        Unknown ``method``; wrong shapes or non-finite ``B``/``nu``/``weights``; NaN
        bounds; ``lower > upper``; non-positive weights; bounds or rows with ``"pinv"``.
    """
    check_method(method)
    B = as_matrix(B)
    m, k = B.shape
    nu = as_vector(nu, "nu", m)
    if weights is not None:
        weights = as_positive(weights, "weights", k, "k")
    if method == "pinv":
        if lower is not None or upper is not None or G is not None or h is not None:
            raise InvalidValueError(
                "lower/upper and G/h are not supported with method='pinv' (it ignores "
                "bounds and rows); use method='qp'"
            )
        dsqrt = None if weights is None else 1.0 / np.sqrt(weights)
        u, rank = pinv_solve(B, nu, dsqrt, PINV_RCOND)
        r = residual(B, u, nu)
        status = "rank_deficient" if rank < m else "unconstrained"
        return AllocationResult(u, status, r, 0, "pinv", r <= tolerance(DEFAULT_TOL, nu))
    return QPAllocator(m, k, weights=weights).solve(B, nu, lower, upper, G=G, h=h)
