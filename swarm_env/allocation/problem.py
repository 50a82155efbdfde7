"""One allocation call as an object, and the allocator's named tolerances.

:class:`AllocationProblem` holds what one :meth:`QPAllocator.solve` call is about (``B``,
``nu``, the box, the inequality rows, the equality tolerance, the point the solvers start
from); the allocator's steps take it instead of the arrays one by one. :data:`TOLERANCES`
is the one set of snap and row tolerances those steps use.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from swarm_env.allocation.pinv import residual

__all__ = ["AllocationProblem", "Tolerances", "TOLERANCES"]


@dataclass(frozen=True)
class Tolerances:
    """Snap and row tolerances of the allocator, each relative to ``max(1, scale)``.

    Attributes
    ----------
    exact_snap : float
        An answer of an exact method (active set, working set, dual): a component this
        close to a bound is at it (scale ``max|u|``).
    identify_snap : float
        An answer of OSQP (ADMM, accurate to ``eps``): a component this close to a bound,
        or a row this close to its limit, is taken as active (scale ``max|u|`` for the
        bounds, ``max|h|`` for the rows).
    refine_snap : float
        Before the active-set refinement, components this close to a bound are moved
        onto it, so that the first working set is right (scale ``max|u|``).
    row : float
        A row ``g u <= h`` holds within ``row * max(1, max|h|)``; a row of an exact
        answer this close to its limit is held.
    iterations_per_variable, iterations_base : int
        The active-set methods (exact and weighted least squares) stop after
        ``per_variable * n + base`` iterations on ``n`` variables.
    """

    exact_snap: float = 1e-12
    identify_snap: float = 1e-7
    refine_snap: float = 1e-9
    row: float = 1e-9
    iterations_per_variable: int = 3
    iterations_base: int = 50

    @staticmethod
    def scaled(rel: float, values: np.ndarray) -> float:
        """``rel * max(1, max|values|)``."""
        return rel * max(1.0, float(np.max(np.abs(values))))

    def row_tolerance(self, h: np.ndarray) -> float:
        """How far ``G u`` may exceed ``h`` and still hold (absolute)."""
        return self.scaled(self.row, h)

    def iteration_limit(self, num_variables: int) -> int:
        """Iteration cap of an active-set method on ``num_variables`` variables."""
        return self.iterations_per_variable * num_variables + self.iterations_base


#: The allocator's tolerances (every step of :class:`~swarm_env.allocation.QPAllocator`).
TOLERANCES = Tolerances()


@dataclass(frozen=True, eq=False)
class AllocationProblem:
    """``min 1/2 u' W u  s.t.  B u = nu,  lo <= u <= hi,  G u <= h`` for one call.

    Attributes
    ----------
    B : (m, k) array
    nu : (m,) array
    lo, hi : (k,) arrays
        The box (``+-inf`` where unbounded).
    tol : float
        Absolute tolerance on ``max|B u - nu|``.
    rows : tuple (G, h) or None
        Inequality rows ``G u <= h`` (unit-norm, ``G`` dense or CSR), None without rows.
    start : (k,) array or None
        The point the solvers start from (the pseudo-inverse answer, or a bounded
        relaxed answer); None until it is known.
    target : (m,) array
        What the equality rows aim at: ``nu``, or for a rank-deficient ``B`` the
        reachable projection of ``nu`` (default ``nu``).
    slack : float
        ``max|nu - target|``: how much a residual bound on ``target`` may lose on ``nu``.
    row_ids : (r,) int array or None
        A name for each row of ``rows`` that stays the same across calls (warm starts).
    row_priorities : (r,) array or None
        Each row's priority in the relaxation (larger gives way later); None: one level.
    """

    B: np.ndarray
    nu: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    tol: float
    rows: tuple | None = None
    start: np.ndarray | None = None
    target: np.ndarray = None  # type: ignore[assignment]  # nu when not given
    slack: float = 0.0
    row_ids: np.ndarray | None = None
    row_priorities: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.target is None:
            object.__setattr__(self, "target", self.nu)

    def replace(self, **changes: object) -> AllocationProblem:
        """A copy with ``changes`` (field names as keywords)."""
        return dataclasses.replace(self, **changes)

    def without_rows(self) -> AllocationProblem:
        """The box-bounded problem (this one if it has no rows)."""
        if self.rows is None:
            return self
        return self.replace(rows=None, row_ids=None, row_priorities=None)

    @property
    def row_tol(self) -> float:
        """:meth:`Tolerances.row_tolerance` of this problem's rows (0 without rows)."""
        return 0.0 if self.rows is None else TOLERANCES.row_tolerance(self.rows[1])

    def residual(self, u: np.ndarray) -> float:
        """``max|B u - nu|``."""
        return residual(self.B, u, self.nu)

    def violation(self, u: np.ndarray) -> float:
        """``max(G u - h, 0)`` over the rows (0 without rows)."""
        if self.rows is None:
            return 0.0
        return max(0.0, float(np.max(self.rows[0] @ u - self.rows[1])))
