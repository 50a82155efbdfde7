"""The box-bounded allocation QP by its dual, as one compiled loop.

Without inequality rows the allocation is ``min 1/2 u' W u  s.t.  B u = nu,  lo <= u <=
hi``, whose dual (:mod:`.dual`, every row a hard equality) has only ``m = n + 2``
multipliers: ``u(y) = clip(W^-1 B' y, lo, hi)``, gradient ``nu - B u(y)`` and generalised
Hessian ``B_F W_F^-1 B_F'`` over the components ``F`` strictly inside the box. A Newton
step is ``O(k m^2)`` arithmetic, a few microseconds at a hundred members; in numpy it is
a dozen array calls on ``(4, 200)`` arrays, whose overhead, not the arithmetic, is what
a call costs (0.5 ms a solve at 100 members, ten times the pseudo-inverse). The kernel
runs the same projected Newton method (Armijo steps, a Levenberg-Marquardt ridge where
``H`` is singular, the same infeasibility proof ``D(y) > E_max``) in one compiled loop,
and ends on the exact solution of the active set it identified (a last Newton step
without ridge, kept when it leaves the active set unchanged): ``B u = nu`` to rounding,
as the working-set solve gives. numba compiles it on first use (cached on disk).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm_env.errors import CallOrderError

__all__ = ["BoxDual", "available", "box_dual"]

try:  # pragma: no cover - import guard
    from numba import njit
except ImportError:  # pragma: no cover - numba missing: the numpy dual (:mod:`.dual`)
    njit = None

_CONVERGED, _INFEASIBLE, _MAX_ITER = 0, 1, 2
_STATUS = ("converged", "infeasible", "max_iter")


@dataclass(frozen=True)
class BoxDual:
    """Outcome of :func:`box_dual`: ``u`` (in the box), the multipliers ``y`` (the next
    call's warm start), ``status`` (``"converged"``, ``"infeasible"`` (a proof) or
    ``"max_iter"``), Newton ``iterations`` and whether a component of ``u`` is at a
    bound (``active``)."""

    u: np.ndarray
    y: np.ndarray
    status: str
    iterations: int
    active: bool


def _evaluate(B, nu, winv, w, lo, hi, y, z, u, grad):
    """``D(y)``; fills ``z = W^-1 B' y``, ``u = clip(z)`` and ``grad = nu - B u``."""
    m, k = B.shape
    value = 0.0
    for j in range(k):
        s = 0.0
        for i in range(m):
            s += B[i, j] * y[i]
        zj = winv[j] * s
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
    return value


def _gram(B, winv, z, lo, hi, H):
    """``H = B_F W_F^-1 B_F'`` over the free components of ``z``; returns its trace."""
    m, k = B.shape
    H[:, :] = 0.0
    for j in range(k):
        if lo[j] < z[j] < hi[j]:
            for a in range(m):
                ba = B[a, j] * winv[j]
                for b in range(a, m):
                    H[a, b] += ba * B[b, j]
    trace = 0.0
    for a in range(m):
        trace += H[a, a]
        for b in range(a):
            H[a, b] = H[b, a]
    return trace


def _solve(H, ridge, g, out, work):
    """``(H + ridge I) out = g`` by Gaussian elimination with partial pivoting; False if
    a pivot vanishes (singular)."""
    m = g.shape[0]
    for a in range(m):
        for b in range(m):
            work[a, b] = H[a, b]
        work[a, a] += ridge
        out[a] = g[a]
    for c in range(m):
        p = c
        for r in range(c + 1, m):
            if abs(work[r, c]) > abs(work[p, c]):
                p = r
        if not abs(work[p, c]) > 1e-300:
            return False
        if p != c:
            for b in range(m):
                work[c, b], work[p, b] = work[p, b], work[c, b]
            out[c], out[p] = out[p], out[c]
        for r in range(c + 1, m):
            f = work[r, c] / work[c, c]
            for b in range(c, m):
                work[r, b] -= f * work[c, b]
            out[r] -= f * out[c]
    for c in range(m - 1, -1, -1):
        s = out[c]
        for b in range(c + 1, m):
            s -= work[c, b] * out[b]
        out[c] = s / work[c, c]
    return True


def _same_free(z, z2, lo, hi):
    for j in range(z.shape[0]):
        if (lo[j] < z[j] < hi[j]) != (lo[j] < z2[j] < hi[j]):
            return False
    return True


def _box_dual(B, nu, winv, w, lo, hi, y, tol, e_max, max_iter):
    m, k = B.shape
    z, u, grad = np.empty(k), np.empty(k), np.empty(m)
    tz, tu, tg = np.empty(k), np.empty(k), np.empty(m)
    H, work = np.empty((m, m)), np.empty((m, m))
    step, trial = np.empty(m), np.empty(m)
    value = _evaluate(B, nu, winv, w, lo, hi, y, z, u, grad)
    ridge = 1e-10
    for it in range(max_iter + 1):
        err = 0.0
        for i in range(m):
            err = max(err, abs(grad[i]))
        if err <= tol:
            # the exact solution of this active set: one Newton step without ridge
            _gram(B, winv, z, lo, hi, H)
            if _solve(H, 0.0, grad, step, work):
                for i in range(m):
                    trial[i] = y[i] + step[i]
                _evaluate(B, nu, winv, w, lo, hi, trial, tz, tu, tg)
                t_err = 0.0
                for i in range(m):
                    t_err = max(t_err, abs(tg[i]))
                if t_err <= err and _same_free(z, tz, lo, hi):
                    return tu, trial.copy(), _CONVERGED, it
            return u, y, _CONVERGED, it
        if value > e_max:
            return u, y, _INFEASIBLE, it
        if it == max_iter:
            break
        trace = _gram(B, winv, z, lo, hi, H)
        scale = max(trace / m, 1e-300)
        accepted = False
        t_value = value
        while ridge < 1e3:
            if not _solve(H, ridge * scale, grad, step, work):
                ridge *= 100.0
                continue
            alpha = 1.0
            for _ in range(8):
                gain = 0.0
                for i in range(m):
                    trial[i] = y[i] + alpha * step[i]
                    gain += grad[i] * alpha * step[i]
                t_value = _evaluate(B, nu, winv, w, lo, hi, trial, tz, tu, tg)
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
            return u, y, _MAX_ITER, it
        ridge = max(1e-10, ridge * 0.01)
        y, trial = trial.copy(), y
        z, tz = tz, z
        u, tu = tu, u
        grad, tg = tg, grad
        value = t_value
    return u, y, _MAX_ITER, max_iter


if njit is not None:
    _evaluate = njit(cache=True, nogil=True)(_evaluate)
    _gram = njit(cache=True, nogil=True)(_gram)
    _solve = njit(cache=True, nogil=True)(_solve)
    _same_free = njit(cache=True, nogil=True)(_same_free)
    _compiled = njit(cache=True, nogil=True)(_box_dual)
else:  # pragma: no cover - numba missing
    _compiled = None


def available() -> bool:
    """Whether the compiled kernel can be used (numba is installed)."""
    return _compiled is not None


def box_dual(
    B: np.ndarray,
    nu: np.ndarray,
    w: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    y0: np.ndarray | None,
    *,
    tol: float,
    max_iter: int = 60,
) -> BoxDual:
    """The box-bounded QP's optimum (or an infeasibility proof) by the compiled dual.

    Parameters
    ----------
    B : (m, k) array
    nu : (m,) array
    w : (k,) array
        Positive diagonal of ``W``.
    lo, hi : (k,) arrays
        The box (``+-inf`` allowed; then no infeasibility proof, only the iteration limit).
    y0 : (m,) array, optional
        Warm start (default zeros: the first step is then the pseudo-inverse's).
    tol : float
        Stop when ``max|B u - nu| <= tol``.
    max_iter : int
    """
    B = np.ascontiguousarray(B, dtype=float)
    w = np.asarray(w, dtype=float)
    reach = np.maximum(np.abs(lo), np.abs(hi))
    e_max = 0.5 * float(np.sum(w * reach * reach)) if np.isfinite(reach).all() else np.inf
    y = np.zeros(B.shape[0]) if y0 is None else np.array(y0, dtype=float)
    args = (B, np.asarray(nu, dtype=float), 1.0 / w, w, lo, hi, y, float(tol), e_max)
    if _compiled is None:  # pragma: no cover - guarded by available()
        raise CallOrderError("numba is not installed: call box_dual only if available()")
    u, y, code, iters = _compiled(*args, int(max_iter))
    active = bool(np.any(u <= lo) or np.any(u >= hi))
    return BoxDual(u, y, _STATUS[code], int(iters), active)
