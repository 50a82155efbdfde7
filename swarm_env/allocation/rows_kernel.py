"""The allocation QP with sparse inequality rows by its dual, as one compiled loop.

``min 1/2 u' W u  s.t.  B u = nu,  lo <= u <= hi,  G u <= h`` with ``G`` sparse (a large
swarm's barrier, grip and speed rows: two to four nonzeros a row). The dual of
:mod:`.dual` with every row at once: ``u(y, mu) = clip(W^-1 (B' y + G' mu), lo, hi)``,
``mu <= 0``, gradient ``(nu - B u, h - G u)`` and generalised Hessian
``C_R W_F^-1 C_R'`` over the rows ``R`` not held at ``mu = 0`` and the components ``F``
strictly inside the box. Rows that do not bind keep a zero multiplier and cost nothing
but their share of ``G' mu`` and ``G u``: a Newton step costs ``O(nnz(G) + k m^2)`` plus
one system in the ``m + |R|`` multipliers of the rows that bind, however many rows there
are (:mod:`.rows_system` eliminates the rows on one member's forces member by member, so
its dense part holds only the rows between members). The elastic interior-point QP
(:mod:`.elastic`) the same problems went to factors a KKT system over every row and
every force at each of its 20-60 iterations.

The loop is :func:`.dual.dual_solve`'s projected Newton method (Bertsekas' epsilon-active
set for the multipliers at zero, Armijo steps, a Levenberg-Marquardt ridge where the
rows that bind are dependent, weak duality's proof ``D > E_max`` that no ``u`` in the box
meets both ``B u = nu`` and the rows) and ends, as :mod:`.box_kernel` does, on the exact
solution of the active set it identified (a last Newton step without ridge, kept when it
changes neither the free components nor the rows held). numba compiles it on first use
(cached on disk).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from swarm_env.allocation.box_kernel import _same_free
from swarm_env.allocation.rows_system import newton_step, system_trace
from swarm_env.errors import CallOrderError, InvalidValueError

__all__ = ["RowsDual", "rows_dual_sparse"]

try:  # pragma: no cover - import guard
    from numba import njit
except ImportError:  # pragma: no cover - numba missing: the elastic QP decides
    njit = None

_CONVERGED, _INFEASIBLE, _MAX_ITER = 0, 1, 2
_STATUS = ("converged", "infeasible", "max_iter")


@dataclass(frozen=True)
class RowsDual:
    """Outcome of :func:`rows_dual_sparse`: ``u`` (in the box), the multipliers ``y`` of
    ``B``'s rows and ``mu`` (``<= 0``) of the inequality rows, ``status``
    (``"converged"``, ``"infeasible"``: no ``u`` in the box meets ``B u = nu`` and the
    rows, a proof; ``"max_iter"``), Newton ``iterations`` and ``exact``: whether ``u`` is
    its active set's exact solution (else it meets the tolerances only)."""

    u: np.ndarray
    y: np.ndarray
    mu: np.ndarray
    status: str
    iterations: int
    exact: bool


def _evaluate(B, nu, winv, w, lo, hi, ptr, idx, val, h, y, mu, z, u, grad):
    """``D(y, mu)``; fills ``z``, ``u = clip(z)`` and ``grad = (nu - B u, h - G u)``."""
    m, k = B.shape
    r = h.shape[0]
    for j in range(k):
        s = 0.0
        for i in range(m):
            s += B[i, j] * y[i]
        z[j] = s
    for p in range(r):
        if mu[p] != 0.0:
            for e in range(ptr[p], ptr[p + 1]):
                z[idx[e]] += val[e] * mu[p]
    value = 0.0
    for j in range(k):
        zj = winv[j] * z[j]
        z[j] = zj
        uj = min(max(zj, lo[j]), hi[j])
        u[j] = uj
        value += 0.5 * w[j] * uj * uj
    for i in range(m):
        s = 0.0
        for j in range(k):
            s += B[i, j] * u[j]
        grad[i] = nu[i] - s
        value += y[i] * grad[i]
    for p in range(r):
        s = 0.0
        for e in range(ptr[p], ptr[p + 1]):
            s += val[e] * u[idx[e]]
        grad[m + p] = h[p] - s
        value += mu[p] * grad[m + p]
    return value


def _errors(m, grad, mu, tol_eq):
    """The largest residual of ``B``'s rows over its tolerance and the largest
    complementarity error of the inequality rows (violated, or binding with a nonzero
    multiplier and slack)."""
    e_eq = 0.0
    for i in range(m):
        e_eq = max(e_eq, abs(grad[i]) / tol_eq[i])
    e_row = 0.0
    for p in range(mu.shape[0]):
        g = grad[m + p]
        if mu[p] < 0.0 or g < 0.0:
            e_row = max(e_row, abs(g))
    return e_eq, e_row


def _rows_dual(
    B, nu, winv, w, lo, hi, ptr, idx, val, h, y, mu, tol_eq, tol_row, e_max, max_iter, block
):
    m, k = B.shape
    r = h.shape[0]
    nnz = idx.shape[0]
    z, u, grad = np.empty(k), np.empty(k), np.empty(m + r)
    tz, tu, tg = np.empty(k), np.empty(k), np.empty(m + r)
    ty, tmu = np.empty(m), np.empty(r)
    ws = (np.empty(k + 1, np.int64), np.empty(k + 1, np.int64), np.empty(k + 1, np.int64),
          np.empty(nnz, np.int64), np.empty(nnz))  # fmt: skip
    rows_buf = np.empty(r, np.int64)
    value = _evaluate(B, nu, winv, w, lo, hi, ptr, idx, val, h, y, mu, z, u, grad)
    ridge = 1e-10
    for it in range(max_iter + 1):
        e_eq, e_row = _errors(m, grad, mu, tol_eq)
        if e_eq <= 1.0 and e_row <= tol_row:
            # the exact solution of this active set: one Newton step without ridge over
            # the rows with a nonzero multiplier, kept if the active set stays the same
            nr = 0
            for p in range(r):
                if mu[p] < 0.0:
                    rows_buf[nr] = p
                    nr += 1
            rows = rows_buf[:nr]
            step = np.empty(m + nr)
            if newton_step(B, winv, z, lo, hi, ptr, idx, val, rows, grad, 0.0, block, ws, step):
                for i in range(m):
                    ty[i] = y[i] + step[i]
                for p in range(r):
                    tmu[p] = mu[p]
                held = True
                for loc in range(nr):
                    t = mu[rows[loc]] + step[m + loc]
                    tmu[rows[loc]] = t
                    if t > 0.0:
                        held = False
                if held:
                    _evaluate(B, nu, winv, w, lo, hi, ptr, idx, val, h, ty, tmu, tz, tu, tg)
                    t_eq, t_row = _errors(m, tg, tmu, tol_eq)
                    if t_eq <= e_eq and t_row <= max(e_row, tol_row) and _same_free(z, tz, lo, hi):
                        return tu, ty.copy(), tmu.copy(), _CONVERGED, it, True
            return u, y, mu, _CONVERGED, it, False
        if value > e_max:
            return u, y, mu, _INFEASIBLE, it, False
        if it == max_iter:
            break
        # Bertsekas' epsilon-active set: multipliers within eps of 0 whose gradient
        # pushes them up go to 0 (below); the others take the Newton step.
        big = 0.0
        for i in range(m):
            big = max(big, abs(y[i]))
        for p in range(r):
            big = max(big, abs(mu[p]))
        e_abs = e_row
        for i in range(m):
            e_abs = max(e_abs, abs(grad[i]))
        eps = min(1e-6 * (1.0 + big), e_abs)
        nr = 0
        for p in range(r):
            if not (mu[p] >= -eps and grad[m + p] > 0.0):
                rows_buf[nr] = p
                nr += 1
        rows = rows_buf[:nr]
        step = np.empty(m + nr)
        scale = max(system_trace(B, winv, z, lo, hi, ptr, idx, val, rows) / (m + nr), 1e-300)
        accepted = False
        t_value = value
        while ridge < 1e3:
            shift = ridge * scale
            if not newton_step(
                B, winv, z, lo, hi, ptr, idx, val, rows, grad, shift, block, ws, step
            ):
                ridge *= 100.0
                continue
            alpha = 1.0
            for _ in range(8):
                gain = 0.0
                for i in range(m):
                    ty[i] = y[i] + alpha * step[i]
                    gain += grad[i] * alpha * step[i]
                for p in range(r):
                    # a held multiplier (within eps of 0, pushed up) moves to 0 with the
                    # step, the projected gradient step of Bertsekas' method: held at
                    # its value instead, a small one with slack would never leave
                    tmu[p] = mu[p] * (1.0 - alpha)
                    gain -= grad[m + p] * mu[p] * alpha
                for loc in range(nr):
                    p = rows[loc]
                    t = min(mu[p] + alpha * step[m + loc], 0.0)
                    gain += grad[m + p] * (t - mu[p] + mu[p] * alpha)
                    tmu[p] = t
                t_value = _evaluate(B, nu, winv, w, lo, hi, ptr, idx, val, h, ty, tmu, tz, tu, tg)
                # sufficient increase, up to the rounding of D near its maximum
                slack = 1e-12 * max(1.0, abs(value))
                if np.isfinite(t_value) and t_value >= value + 1e-4 * gain - slack:
                    accepted = True
                    break
                alpha *= 0.5
            if accepted:
                break
            ridge *= 100.0
        if not accepted:
            return u, y, mu, _MAX_ITER, it, False
        ridge = max(1e-10, ridge * 0.01)
        y, ty = ty, y
        mu, tmu = tmu, mu
        z, tz = tz, z
        u, tu = tu, u
        grad, tg = tg, grad
        value = t_value
    return u, y, mu, _MAX_ITER, max_iter, False


if njit is not None:
    _evaluate = njit(cache=True, nogil=True)(_evaluate)
    _errors = njit(cache=True, nogil=True)(_errors)
    _compiled = njit(cache=True, nogil=True)(_rows_dual)
else:  # pragma: no cover - numba missing
    _compiled = None


def available() -> bool:
    """Whether the compiled kernel can be used (numba is installed)."""
    return _compiled is not None


def rows_dual_sparse(
    B: np.ndarray,
    nu: np.ndarray,
    w: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    G: sp.csr_matrix,
    h: np.ndarray,
    y0: np.ndarray | None = None,
    mu0: np.ndarray | None = None,
    *,
    tol: float | np.ndarray,
    row_tol: float,
    block: int = 1,
    max_iter: int = 40,
) -> RowsDual:
    """The QP with sparse rows (module docstring): its optimum, or a proof that the box
    and the rows leave no ``u`` with ``B u = nu``.

    Parameters
    ----------
    B : (m, k) array
    nu : (m,) array
    w : (k,) array
        Positive diagonal of ``W``.
    lo, hi : (k,) arrays
        The box (finite for the infeasibility proof; ``+-inf`` allowed).
    G : (r, k) sparse matrix (CSR)
    h : (r,) array
    y0 : (m,) array, optional
        Warm start of ``B``'s multipliers (the box-only dual's, say).
    mu0 : (r,) array, optional
        Warm start of the rows' multipliers (projected onto ``mu <= 0``); default zeros.
    tol : float or (m,) array
        Stop when every row of ``B`` has ``|B u - nu| <= tol`` ...
    row_tol : float
        ... and every inequality row holds to ``row_tol`` (binding rows with a nonzero
        multiplier at their limit to ``row_tol``).
    block : int
        Columns per group (a member's forces: the swarm's dimension). Rows within one
        group are eliminated group by group in each Newton step (same step, less work);
        1 treats every row on two or more columns as coupling.
    max_iter : int
    """
    if _compiled is None:  # pragma: no cover - guarded by available()
        raise CallOrderError("numba is not installed: call rows_dual_sparse only if available()")
    if int(block) < 1:
        raise InvalidValueError(f"block must be a positive number of columns; got {block!r}")
    if not (sp.issparse(G) and G.format == "csr"):
        G = sp.csr_matrix(G)
    if not G.has_sorted_indices:  # each row's groups in order (the elimination needs it)
        G = G.sorted_indices()
    B = np.ascontiguousarray(B, dtype=float)
    w = np.asarray(w, dtype=float)
    m, r = B.shape[0], G.shape[0]
    nu = np.asarray(nu, dtype=float)
    reach = np.maximum(np.abs(lo), np.abs(hi))
    # the largest primal value in the box (weak duality: D above it is a proof)
    e_max = 0.5 * float(np.sum(w * reach * reach)) if np.isfinite(reach).all() else np.inf
    y = np.zeros(m) if y0 is None else np.array(y0, dtype=float)
    mu = np.zeros(r) if mu0 is None else np.minimum(np.array(mu0, dtype=float), 0.0)
    tols = np.broadcast_to(np.asarray(tol, dtype=float), (m,)).copy()
    u, y, mu, code, iters, exact = _compiled(
        B, nu, 1.0 / w, w, np.asarray(lo, dtype=float), np.asarray(hi, dtype=float),
        G.indptr, G.indices, np.asarray(G.data, dtype=float),
        np.asarray(h, dtype=float), y, mu, tols, float(row_tol), e_max, int(max_iter),
        int(block),
    )  # fmt: skip
    return RowsDual(u, y, mu, _STATUS[code], int(iters), bool(exact))
