"""The allocation's result object, its statuses and the constants every solver shares."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "DEFAULT_GAMMA",
    "DEFAULT_TOL",
    "METHODS",
    "PINV_RCOND",
    "STATUSES",
    "AllocationResult",
    "default_priorities",
]

#: All values :attr:`AllocationResult.status` can take (see :mod:`swarm_env.allocation`).
STATUSES: tuple[str, ...] = (
    "optimal",
    "unconstrained",
    "rank_deficient",
    "infeasible",
    "overridden",
    "solver_inaccurate",
)
#: Relative singular-value cutoff of the pseudo-inverse (``s < rcond * s_max`` dropped).
PINV_RCOND: float = 1e-9
#: Relative equality tolerance: ``max|B u - nu| <= tol * max(1, max|nu|)``.
DEFAULT_TOL: float = 1e-6
#: Weight of the (prioritised) residual against the effort in the infeasible fallback.
DEFAULT_GAMMA: float = 1e6
#: Valid ``method`` arguments of :func:`swarm_env.allocation.allocate`.
METHODS: tuple[str, ...] = ("qp", "pinv")


@dataclass(frozen=True, eq=False)
class AllocationResult:
    """Outcome of one allocation.

    Attributes
    ----------
    u : numpy.ndarray, shape (k,)
        Stacked member forces (member-major).  Always finite; within the bounds when
        bounds were given.
    status : str
        One of :data:`STATUSES`; see :mod:`swarm_env.allocation`.
    residual : float
        ``max|B u - nu|`` of the returned ``u``.
    iterations : int
        Solver iterations spent (dual Newton, OSQP ADMM, LP simplex, active-set and
        interior-point iterations);
        0 for the pinv / fast path.
    method : str
        Algorithm that produced ``u``: ``"pinv"`` (SVD pseudo-inverse, also the QP
        fast path), ``"working_set"`` (the previous call's active set, solved exactly
        and verified by the KKT conditions), ``"osqp"`` (OSQP identified the active
        set; the answer is that set's exact solution), ``"active_set"`` (exact
        active-set refinement near the feasibility boundary), ``"dual"`` (the
        projected Newton dual), ``"elastic"`` (the elastic QP by the interior-point
        method: the rows of a large swarm), ``"wls"`` (the relaxed answer when
        ``B u = nu`` cannot hold) or ``"clip"`` (clipped pinv, last resort
        when every solver failed).
    feasible : bool
        True when ``residual`` is within the tolerance (``B u = nu`` holds), the bounds
        hold and no inequality row is violated.
    inequality_violation : float
        ``max(G u - h, 0)`` over the inequality rows (0 without rows).  Positive only
        when no ``u`` within the bounds satisfies every row; the largest excess of a row
        is then the least the box allows (this is it), and the other rows hold.
    shortfall : numpy.ndarray, shape (m,), or None
        ``B u - nu`` row by row where ``B u = nu`` was relaxed (statuses
        ``"infeasible"`` and ``"overridden"``): which of the center, temperature and
        potential rows gave way, and by how much. None where it holds.
    """

    u: np.ndarray
    status: str
    residual: float
    iterations: int
    method: str
    feasible: bool
    inequality_violation: float = 0.0
    shortfall: np.ndarray | None = None


def default_priorities(num_outputs: int) -> np.ndarray:
    """Default row priorities of the relaxation (when ``B u = nu`` cannot hold).

    Centre rows get 10, the last two rows (temperature rate, potential second
    derivative) get 1: when ``B u = nu`` cannot hold the centre acceleration is kept in
    preference to the shape of the swarm. The swarm's own dynamics restore its
    temperature and spread (damping, the pair law's equilibrium radius); nothing but
    the centre law restores its position, so a centre left behind stays behind.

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
        pri[:-2] = 10.0
    return pri


def replace_status(result: AllocationResult, status: str) -> AllocationResult:
    """A copy of ``result`` with another status (feasibility follows the residual)."""
    return AllocationResult(
        result.u,
        status,
        result.residual,
        result.iterations,
        result.method,
        result.feasible,
        result.inequality_violation,
        result.shortfall,
    )
