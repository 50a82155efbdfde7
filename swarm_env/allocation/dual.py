"""The allocation's dual: a projected Newton method in ``m + r`` variables, not ``k``.

The allocation problem has few coupling rows (``m = n + 2`` rows of ``B``, and the few
inequality rows that bind) and a diagonal effort ``W`` with a box, so its dual is small:

    primal   min_{lo <= u <= hi}  1/2 u' W u  +  sum_i  phi_i((C u - c)_i)
    dual     max_y  D(y) = min_{lo <= u <= hi} [1/2 u' W u - y' (C u - c)] - sum_i y_i^2 / (2 g_i)

with ``C = [B; G]``, ``c = [nu; h]``. A row ``i`` is an equality (``y_i`` free) or an
inequality ``(C u)_i <= c_i`` (``y_i <= 0``); it is *hard* for ``g_i = inf`` and *soft*
for finite ``g_i`` (``phi_i(s) = g_i s^2 / 2``, or ``g_i max(s, 0)^2 / 2`` for an
inequality): a soft row is met in weighted least squares. The inner minimum is separable,
``u(y) = clip(W^-1 C' y, lo, hi)``, ``D`` is concave and piecewise quadratic with
gradient ``c - C u(y) - y / g`` and generalised Hessian ``-(C_F W_F^-1 C_F' + diag(1/g))``
(``F`` the components of ``u(y)`` strictly inside the box). Each Newton step costs one
``(m + r)`` system and ``O(k (m + r)^2)`` products, against the ``O(k^2)`` and more of a
primal method: the method that makes the allocation scale with the member count.

Weak duality gives the infeasibility proof: every primal value within the box is at most
``E_max`` (the effort ``1/2 sum w max(lo^2, hi^2)`` plus each soft row's largest penalty
there), so ``D(y) > E_max`` for some ``y`` proves that no ``u`` in the box meets the hard
rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DualSolution", "dual_solve", "relaxed_solve"]

# Armijo sufficient-increase constant.
_ARMIJO = 1e-4
#: Weight of the lower-priority rows against the effort when the top rows are held
#: exact (:func:`relaxed_solve`, step 1): large enough that their residual, not the
#: effort, decides (the answer agrees with 100x the weight to 5 digits), small enough
#: that the dual stays well conditioned.
LEXICOGRAPHIC_WEIGHT = 100.0


@dataclass(frozen=True)
class DualSolution:
    """Outcome of :func:`dual_solve`.

    Attributes
    ----------
    u : (k,) array
        ``u(y)``, within the box.
    y : (m + r,) array
        The multipliers (warm start of the next call).
    status : {"converged", "infeasible", "max_iter"}
        ``"infeasible"``: ``D(y)`` exceeded every primal value in the box (a proof).
    iterations : int
    """

    u: np.ndarray
    y: np.ndarray
    status: str
    iterations: int


def dual_solve(
    C: np.ndarray,
    c: np.ndarray,
    num_equalities: int,
    w: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    gamma: np.ndarray,
    y0: np.ndarray | None = None,
    *,
    tol: np.ndarray | float,
    max_iter: int = 60,
) -> DualSolution:
    """Maximise the dual ``D`` (module docstring) by projected Newton steps.

    Parameters
    ----------
    C : (q, k) array
        Rows: ``num_equalities`` equalities first, then inequalities ``(C u)_i <= c_i``.
    c : (q,) array
    num_equalities : int
    w : (k,) array
        Positive diagonal of ``W``.
    lo, hi : (k,) arrays
        The box (``+-inf`` allowed).
    gamma : (q,) array
        Row weights ``g_i`` (``inf`` for a hard row).
    y0 : (q,) array, optional
        Warm start (projected onto the sign constraints).
    tol : float or (q,) array
        Stop when every hard row's residual and every soft row's optimality error is
        below it.
    max_iter : int

    Returns
    -------
    DualSolution
    """
    with np.errstate(over="ignore", invalid="ignore"):  # divergence shows as -inf values
        return _dual_solve(C, c, num_equalities, w, lo, hi, gamma, y0, tol, max_iter)


def _dual_solve(C, c, num_equalities, w, lo, hi, gamma, y0, tol, max_iter) -> DualSolution:
    q, k = C.shape
    ineq = np.arange(q) >= num_equalities
    winv = 1.0 / w
    ginv = np.where(np.isfinite(gamma), 1.0 / np.where(np.isfinite(gamma), gamma, 1.0), 0.0)
    tol = np.broadcast_to(np.asarray(tol, dtype=float), (q,))
    # Largest primal value in the box: the effort plus every soft row's largest penalty.
    # (infinite with an unbounded component: then no proof, only the iteration limit)
    reach = np.maximum(np.abs(lo), np.abs(hi))
    e_max = np.inf
    if np.isfinite(reach).all():
        e_max = 0.5 * float(np.sum(w * reach * reach))
        soft = np.isfinite(gamma)
        if soft.any():
            worst = np.abs(C[soft]) @ reach + np.abs(c[soft])
            e_max += 0.5 * float(np.sum(gamma[soft] * worst * worst))
    y = np.zeros(q) if y0 is None else np.array(y0, dtype=float)
    y[ineq] = np.minimum(y[ineq], 0.0)

    def evaluate(yv: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        z = winv * (C.T @ yv)
        u = np.clip(z, lo, hi)
        cu = C @ u
        value = 0.5 * float(u @ (w * u)) - float(yv @ (cu - c)) - 0.5 * float(yv @ (ginv * yv))
        grad = c - cu - ginv * yv
        if not (np.isfinite(value) and np.isfinite(grad).all()):
            value = -np.inf
        return value, grad, u, z

    value, grad, u, z = evaluate(y)
    ridge_factor = 1e-10
    for it in range(1, max_iter + 1):
        # Inequality multipliers at 0 whose gradient pushes them positive stay at 0.
        held = ineq & (y >= 0.0) & (grad >= 0.0)
        err = np.where(held, 0.0, np.abs(grad))
        if np.all(err <= tol):
            return DualSolution(u, y, "converged", it - 1)
        if value > e_max:
            return DualSolution(u, y, "infeasible", it - 1)
        # Bertsekas' epsilon-active set: multipliers close to 0 and pushed up are held
        # too, so the projection does not spoil the Newton direction.
        eps = min(1e-6 * (1.0 + float(np.abs(y).max())), float(np.abs(err).max()))
        held = ineq & (y >= -eps) & (grad > 0.0)
        free_rows = ~held
        free = (z > lo) & (z < hi)
        Cr = C[free_rows][:, free]
        H = (Cr * winv[free]) @ Cr.T
        H[np.diag_indices_from(H)] += ginv[free_rows]
        scale = max(float(np.trace(H)) / max(1, H.shape[0]), 1e-300)
        g_r = grad[free_rows]
        accepted = False
        # Levenberg-Marquardt: a ridge that grows while the step fails keeps the step an
        # ascent direction where few components are free (H singular, rows dependent).
        while ridge_factor < 1e3:
            Hr = H.copy()
            Hr[np.diag_indices_from(Hr)] += ridge_factor * scale
            step = np.zeros(q)
            try:
                step[free_rows] = np.linalg.solve(Hr, g_r)
            except np.linalg.LinAlgError:
                ridge_factor *= 100.0
                continue
            step[held] = 0.0
            alpha = 1.0
            for _ in range(12):
                trial = y + alpha * step
                trial[ineq] = np.minimum(trial[ineq], 0.0)
                t_value, t_grad, t_u, t_z = evaluate(trial)
                gain = _ARMIJO * float(grad @ (trial - y))
                if t_value > -np.inf and t_value >= value + gain and t_value >= value:
                    accepted = True
                    break
                alpha *= 0.5
            if accepted:
                break
            ridge_factor *= 100.0
        if not accepted:
            return DualSolution(u, y, "max_iter", it)
        ridge_factor = max(1e-10, ridge_factor * 0.01)
        y, value, grad, u, z = trial, t_value, t_grad, t_u, t_z
    held = ineq & (y >= 0.0) & (grad >= 0.0)
    err = np.where(held, 0.0, np.abs(grad))
    status = "converged" if np.all(err <= tol) else "max_iter"
    if status != "converged" and value > e_max:
        status = "infeasible"
    return DualSolution(u, y, status, max_iter)


def relaxed_solve(
    B: np.ndarray,
    nu: np.ndarray,
    w: np.ndarray,
    v: np.ndarray,
    priorities: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    tol: float,
    y0: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, int] | None:
    """The box-bounded answer when ``B u = nu`` cannot hold: least squares by priority.

    1. If the box allows the highest-priority rows (temperature and potential) alone,
       they are met exactly and the others in least squares:
       ``min 1/2 [u' W u + g |B_c u - nu_c|^2]`` s.t. ``B_top u = nu_top``
       (``g`` = :data:`LEXICOGRAPHIC_WEIGHT` times the largest effort weight).
    2. Otherwise every row is met in weighted least squares, ``min 1/2 [u' W u +
       (B u - nu)' V (B u - nu)]`` (``V = diag(v)``, ``v = gamma priorities^2``: QCAT's
       ``wls_alloc``).

    Returns
    -------
    (u, y, iterations), or None if the dual method did not converge (the caller then
    uses the primal active-set method).
    """
    m = B.shape[0]
    tols = np.full(m, 1e-9 * max(1.0, float(np.max(np.abs(nu)))))
    top = priorities >= priorities.max()
    iters = 0
    if not top.all():
        # Lexicographic: the top rows exact if the box allows them (the other rows then
        # in least squares), else every row in weighted least squares.
        gamma = np.where(top, np.inf, LEXICOGRAPHIC_WEIGHT * float(w.max()))
        sol = dual_solve(B, nu, m, w, lo, hi, gamma, y0, tol=np.where(top, 0.5 * tol, tols))
        iters += sol.iterations
        if sol.status == "converged":
            return sol.u, sol.y, iters
    sol = dual_solve(B, nu, m, w, lo, hi, v, None, tol=tols)
    iters += sol.iterations
    if sol.status != "converged":
        return None
    return sol.u, sol.y, iters
