"""One OSQP problem ``min 1/2 u'Wu s.t. B u = t, lo <= u <= hi, G u <= h`` of fixed pattern.

The constraint matrix is ``A = [B; I; G]`` with ``B`` and ``G`` stored as fully dense
blocks, so a new ``B`` (and new rows) are written straight into the CSC data array in a
fixed order: no sparse matrix is built per call.  ``G`` has a fixed number of slots;
unused slots are zero rows with an infinite limit.
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp

__all__ = ["OSQP_INF", "OsqpProblem", "SOLVED", "PRIMAL_INFEASIBLE"]

SOLVED = osqp.SolverStatus.OSQP_SOLVED
PRIMAL_INFEASIBLE = (
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE,
)
# osqp's OSQP_INFTY: bounds beyond it are "no bound" (the public wrapper clamps to it).
OSQP_INF = 1e30


def _csc_pattern(m: int, k: int, r: int, data: np.ndarray) -> sp.csc_matrix:
    """CSC matrix ``[B; I; G]`` of shape ``(m + k + r, k)`` with dense ``B`` and ``G`` blocks.

    Column ``j`` holds rows ``0..m-1`` (``B[:, j]``), then row ``m + j`` (the identity),
    then rows ``m + k .. m + k + r - 1`` (``G[:, j]``), so
    ``data.reshape(k, m + 1 + r)`` is ``[B.T | 1 | G.T]``: the fixed update order.
    """
    rows = np.empty((k, m + 1 + r), dtype=np.int64)
    rows[:, :m] = np.arange(m)
    rows[:, m] = m + np.arange(k)
    rows[:, m + 1 :] = m + k + np.arange(r)
    indptr = np.arange(k + 1) * (m + 1 + r)
    return sp.csc_matrix((data.copy(), rows.ravel(), indptr), shape=(m + k + r, k))


class OsqpProblem:
    """The allocation QP in OSQP, set up once and then updated and solved in place.

    Updates and solves go straight to the compiled solver object when the installed
    osqp exposes it (osqp >= 1.0: ``OSQP._solver``): the public wrapper rebuilds an
    info namespace and a derivative cache on every call, ~15 us, which is a quarter of
    a warm solve at M = 6.  Otherwise the public API is used.

    Parameters
    ----------
    weights : (k,) array
        Diagonal of ``W``.
    B : (m, k) array
        Representative (row-normalised) effectiveness matrix: OSQP's equilibration is
        computed from it once.
    slots : int
        Number of inequality rows the problem holds (0 for none).
    settings : keyword arguments for ``osqp.OSQP.setup``.
    """

    def __init__(self, weights: np.ndarray, B: np.ndarray, slots: int, **settings: object):
        m, k = B.shape
        self.m, self.k, self.slots = m, k, slots
        self.Ax = np.ones(k * (m + 1 + slots))
        view = self.Ax.reshape(k, m + 1 + slots)
        self.Ax_B = view[:, :m]
        self.Ax_G = view[:, m + 1 :]
        self.l = np.full(m + k + slots, -OSQP_INF)
        self.u = np.full(m + k + slots, OSQP_INF)
        # Zero rows (swarm at rest, all members at the centre) would get an extreme
        # equilibration factor that stays frozen for later calls: use a generic row.
        Bs = B.copy()
        Bs[~np.any(Bs, axis=1)] = 1.0 / np.sqrt(k)
        self.Ax_B[...] = Bs.T
        self.Ax_G[...] = 1.0 / np.sqrt(k)
        self.l[:m] = self.u[:m] = 0.0
        self.solver = osqp.OSQP()
        self.solver.setup(
            sp.csc_matrix(sp.diags(weights)),
            np.zeros(k),
            _csc_pattern(m, k, slots, self.Ax),
            self.l,
            self.u,
            verbose=False,
            **settings,
        )
        raw = getattr(self.solver, "_solver", None)
        needed = ("update_data_vec", "update_data_mat", "solve", "info", "solution")
        self.raw = raw if raw is not None and all(hasattr(raw, a) for a in needed) else None
        self.warm = False  # the solver's iterate is a good warm start
        self._result: object = None

    def load(
        self,
        Bn: np.ndarray,
        target: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        G: np.ndarray | None = None,
        h: np.ndarray | None = None,
    ) -> bool:
        """Write a new problem into the fixed pattern; False if OSQP refused the update."""
        m, k = self.m, self.k
        self.Ax_B[...] = Bn.T
        self.l[:m] = target
        self.u[:m] = target
        np.maximum(lo, -OSQP_INF, out=self.l[m : m + k])
        np.minimum(hi, OSQP_INF, out=self.u[m : m + k])
        if self.slots:
            r = 0 if G is None else G.shape[0]
            self.Ax_G[:, :r] = G.T if r else 0.0
            self.Ax_G[:, r:] = 0.0
            self.u[m + k : m + k + r] = h if r else 0.0
            self.u[m + k + r :] = OSQP_INF
        if self.raw is None:
            self.solver.update(Ax=self.Ax, l=self.l, u=self.u)
            return True
        ok = self.raw.update_data_vec(None, self.l, self.u) == 0
        return self.raw.update_data_mat(None, None, self.Ax, None) == 0 and ok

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
        """Primal infeasibility certificate of the last solve (all constraint rows)."""
        if self.raw is None:
            return np.array(self._result.prim_inf_cert, dtype=float)
        return np.array(self.raw.solution.prim_inf_cert, dtype=float)

    def warm_start(self, x: np.ndarray) -> None:
        """Restart the iterate at ``x`` with zero duals."""
        self.solver.warm_start(x=x, y=np.zeros(self.m + self.k + self.slots))
