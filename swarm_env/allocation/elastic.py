"""The relaxed allocation as one elastic QP, by an interior-point method (PIQP).

When ``B u = nu``, the box and the hard rows ``G u <= h`` cannot all hold, the order is:
the rows first, then the top-priority rows of ``B`` (by default the center), then the
others (temperature, potential) in least squares, then the effort. Stated as one convex
QP with *exact penalties* (Fletcher's elastic mode):

    min  1/2 u' W u + 1/2 sum_soft g_i s_i^2 + rho_top sum_top |s_i|
         + rho_rows (sum_j t_j + TAU_WEIGHT tau)
    s.t. s = D (B u - nu),  G u - t <= h,  0 <= t <= tau,  lo <= u <= hi,

``D`` scaling each row of ``B`` to unit norm. An L1 penalty is exact: once its weight
exceeds the multiplier the constraint would have as a hard one, the penalised problem's
answer meets the constraint exactly whenever it can be met. So the rows hold exactly
when the box allows them; where it does not, the largest excess ``tau`` comes first (the
least possible unless lowering it raises the excesses' sum :data:`TAU_WEIGHT` times as
much: about that many rows giving way together) and every other row holds as far as it
can (the pairs that cannot brake give way, the others hold: a uniform relaxation of
every row would loosen rows that could hold); the top rows likewise under them. With
``exact=True`` every row of ``B`` gets an exact penalty (the top rows a level above the
others), so the answer meets ``B u = nu`` whenever the box and the rows allow: the QP
with hard rows, solved without first deciding whether it is feasible. The weights come
from the problem's own scale (:func:`gradient_bound`), :data:`LEVEL_RATIO` apart per
level.

Rows of several priorities (the barriers between members above the robots' grip and
speed limits) are relaxed level by level by :func:`~.fallback.relaxed_rows_solve`: this
QP once per level, that level's rows elastic and the levels above as ``hard`` rows at
the excess found for them.

A problem with every constraint elastic always has an interior: the interior-point
method converges in a few tens of iterations whatever the degeneracy of the hard
problem, in time that grows with the nonzeros, not with the number of constraints that
enter or leave the active set (a primal active-set method takes one iteration per
change: 700 iterations on the first tick of 100 point masses).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import piqp
import scipy.sparse as sp

from swarm_env.allocation.dual import lexicographic_weights

__all__ = ["ElasticSolution", "elastic_solve", "gradient_bound"]

#: Ratio between consecutive levels of the exact penalties (rows over top rows over the
#: soft rows' largest gradient).
LEVEL_RATIO = 1e2
#: The largest excess's weight over the excesses' sum (relaxed answers). Fixed, not a
#: multiple of the number of rows passed: rows that never bind (a pair entering the
#: neighbour search's reach) leave the relaxed answer as it was, so it does not jump
#: from tick to tick with the row count.
TAU_WEIGHT = 200.0
#: PIQP's absolute and relative tolerances.
_EPS = (1e-9, 1e-10)


@dataclass(frozen=True)
class ElasticSolution:
    """Outcome of :func:`elastic_solve`.

    Attributes
    ----------
    u : (k,) array
        The forces, within the box.
    row_excess : (r,) array
        How far each hard row gave way (``max(G u - h, 0)``, zero where it held).
    top_exact : bool
        Whether the top-priority rows of ``B u = nu`` held (within ``tol``).
    status : str
        PIQP's status name (``"PIQP_SOLVED"`` when converged).
    iterations : int
    """

    u: np.ndarray
    row_excess: np.ndarray
    top_exact: bool
    status: str
    iterations: int

    @property
    def converged(self) -> bool:
        return self.status == "PIQP_SOLVED"


def gradient_bound(nun: np.ndarray, w: np.ndarray, soft_w: np.ndarray, reach: float) -> float:
    """The scale of the smooth part's gradient: the effort's ``max(w) reach`` (``reach``:
    the box's largest component) plus each soft row's ``g_i |nu_i|`` (``nun``: ``nu`` per
    unit-norm row of ``B``), its gradient at ``u = 0``. The exact penalties are
    :data:`LEVEL_RATIO` times this scale, each level above :data:`LEVEL_RATIO` times the
    one below. (A bound over the whole box, ``|nu_i| + |B_i|_1 reach`` a row, is ``sqrt k``
    times larger and costs the interior-point method its duality-gap test.)
    """
    return max(float(w.max()) * reach + float(np.sum(soft_w * np.abs(nun))), 1.0)


def elastic_solve(
    B: np.ndarray,
    nu: np.ndarray,
    w: np.ndarray,
    priorities: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    G=None,
    h: np.ndarray | None = None,
    *,
    tol: float,
    exact: bool = False,
    top_exact: bool = True,
    hard: tuple | None = None,
) -> ElasticSolution:
    """The relaxed allocation in the stated order (module docstring), one PIQP solve.

    Parameters
    ----------
    B : (m, k) array
    nu : (m,) array
    w : (k,) array
        Positive effort weights.
    priorities : (m,) array
        The rows with the largest priority are the top rows (L1, exact when the box and
        the rows allow); the others are met in least squares, weighted by
        :func:`~.dual.lexicographic_weights` (per unit-norm row). All equal: every row in
        least squares.
    lo, hi : (k,) arrays
        The box (finite).
    G, h : (r, k) array or sparse matrix and (r,) array, optional
        Hard rows ``G u <= h`` (unit-norm rows).
    tol : float
        Tolerance on ``B u = nu`` (absolute, as :func:`~.pinv.tolerance`).
    exact : bool, optional
        Every row of ``B u = nu`` as an exact penalty too (the top rows a level above the
        others), so that ``B u = nu`` holds whenever the box and the rows allow it; the
        least squares then only share what the L1 level leaves undecided. Without it the
        rows below the top are met in least squares only (never exactly: the answer
        when ``B u = nu`` is known not to hold).
    top_exact : bool, optional
        False: no exact level for the top rows either; every row of ``B`` in weighted
        least squares, the top rows' weight ``(priority ratio)^2`` times the others'
        (the answer when the top rows cannot hold: the center 100 times heavier than T
        and J by default, as in QCAT's ``wls_alloc``, rather than T and J giving up all
        to spare the center its last millimetre).
    hard : tuple (G_hard, h_hard), optional
        Rows that never give way (``G_hard u <= h_hard``, no excess variable): the rows of
        a higher priority at the excess an earlier solve found for them, plus the row
        tolerance (:func:`~.fallback.relaxed_rows_solve`). Without an interior they can
        stall the interior-point method (on conflicts of twelve random dense rows in a
        16-force box it stopped at its iteration limit on 8 of 12; with rows on 2-4
        forces, as the swarm's, it met the held rows within a percent on 76 of 78; on
        the 1,000 point masses' conflicts it converged in 80-270 iterations), so the
        caller checks the answer.
    """
    m, k = B.shape
    r = 0 if G is None else G.shape[0]
    norms = np.sqrt(np.einsum("ij,ij->i", B, B))
    norms = np.where(norms > 0, norms, 1.0)
    Bn, nun = B / norms[:, None], nu / norms
    top = priorities >= priorities.max()
    if top.all() or not top_exact:
        top = np.zeros(m, dtype=bool)
    # the soft rows' weights (per unit-norm row already), on the scaled residuals
    soft_w = np.where(top, 0.0, lexicographic_weights(B, w, priorities) * norms**2)
    bounds = np.concatenate([np.abs(lo[np.isfinite(lo)]), np.abs(hi[np.isfinite(hi)])])
    reach = float(bounds.max()) if bounds.size else 1.0
    grad = gradient_bound(nun, w, soft_w, reach)
    l1 = np.ones(m, dtype=bool) if exact else top  # the rows of B with an exact penalty
    l1_w = grad * LEVEL_RATIO ** np.where(top, 2 if exact else 1, 1)
    rho_rows = LEVEL_RATIO * float(l1_w.max())
    nt = int(l1.sum())
    # x = [u (k), s (m: scaled residuals), e (nt: |s| on the L1 level), t (r: each row's
    # excess), tau (the largest excess; relaxed answers only)]. The rows' cost sum t keeps
    # every row that can hold exact; tau, TAU_WEIGHT times heavier, puts the largest
    # excess first: no row gives way by more than it must.
    nr = r + (1 if r and not exact else 0)
    sizes = (k, m, nt, nr)
    P = sp.diags(np.concatenate([w, soft_w, np.zeros(nt + nr)]), format="csc")
    c = np.concatenate([np.zeros(k + m), l1_w[l1], np.full(r, rho_rows),
                        np.full(nr - r, rho_rows * TAU_WEIGHT)])  # fmt: skip
    n = sum(sizes)
    s0, e0, t0 = k, k + m, k + m + nt  # where s, e and t start in x
    # B_n u - s = nu_n
    bi, bj = np.nonzero(Bn)
    A = _coo([(bi, bj, Bn[bi, bj]), (np.arange(m), s0 + np.arange(m), -np.ones(m))], m, n)
    # |s_l1| <= e: s - e <= 0 and -s - e <= 0, then G u - t <= h and t <= tau
    idx, one = np.arange(nt), np.ones(nt)
    parts = [(idx, s0 + np.flatnonzero(l1), one), (idx, e0 + idx, -one),
             (nt + idx, s0 + np.flatnonzero(l1), -one), (nt + idx, e0 + idx, -one)]  # fmt: skip
    upper = [np.zeros(2 * nt)]
    if r:
        Gc = sp.coo_matrix(G)
        rid, ones_r = np.arange(r), np.ones(r)
        parts += [(2 * nt + Gc.row, Gc.col, Gc.data), (2 * nt + rid, t0 + rid, -ones_r)]
        upper.append(np.asarray(h, dtype=float))
        if nr > r:
            base = 2 * nt + r
            parts += [(base + rid, t0 + rid, ones_r), (base + rid, np.full(r, t0 + r), -ones_r)]
            upper.append(np.zeros(r))
    ni = 2 * nt + r + (nr - r) * r
    if hard is not None:  # G_hard u <= h_hard, no excess
        Hc = sp.coo_matrix(hard[0])
        parts.append((ni + Hc.row, Hc.col, Hc.data))
        upper.append(np.asarray(hard[1], dtype=float))
        ni += Hc.shape[0]
    Gi = _coo(parts, ni, n)
    x_l = np.concatenate([lo, np.full(m + nt, -np.inf), np.zeros(nr)])
    x_u = np.concatenate([hi, np.full(m + nt + nr, np.inf)])
    solver = piqp.SparseSolver()
    settings = solver.settings
    settings.verbose = False
    settings.eps_abs, settings.eps_rel = _EPS
    settings.max_iter = 200
    solver.setup(P, c, A, nun, Gi, None, np.concatenate(upper), x_l, x_u)
    status = solver.solve()
    x = np.asarray(solver.result.x, dtype=float)
    if x.shape != (sum(sizes),) or not np.isfinite(x).all():
        u = np.clip(np.zeros(k), lo, hi)
    else:
        u = np.clip(x[:k], lo, hi)
    excess = np.zeros(0) if r == 0 else np.maximum(G @ u - h, 0.0)
    top_exact = bool(np.all(np.abs(B[top] @ u - nu[top]) <= tol)) if top.any() else False
    return ElasticSolution(u, excess, top_exact, status.name, int(solver.result.info.iter))


def _coo(parts: list[tuple], rows: int, cols: int) -> sp.csc_matrix:
    """A CSC matrix from ``(row, col, value)`` triplets."""
    i = np.concatenate([np.asarray(p[0]) for p in parts]) if parts else np.zeros(0, int)
    j = np.concatenate([np.asarray(p[1]) for p in parts]) if parts else np.zeros(0, int)
    v = np.concatenate([np.asarray(p[2], dtype=float) for p in parts]) if parts else np.zeros(0)
    return sp.csc_matrix((v, (i, j)), shape=(rows, cols))
