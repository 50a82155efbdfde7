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
import scipy.sparse as sp

from swarm_env.allocation.problem import TOLERANCES

__all__ = [
    "DualSolution",
    "dual_solve",
    "lexicographic_weights",
    "relaxed_solve",
    "rows_dual",
]

# Armijo sufficient-increase constant, and the step halvings tried before the ridge
# grows (a step that still fails after a few halvings is no ascent direction: the
# generalised Hessian is near singular there, and a larger ridge is what helps).
_ARMIJO = 1e-4
_HALVINGS = 8
#: Weight of the rows met in least squares against the effort (:func:`relaxed_solve`,
#: the elastic QP), times the largest effort weight, per unit-norm row
#: (:func:`lexicographic_weights`): large enough that their residual, not the effort,
#: decides, small enough that the dual and the interior-point method stay well
#: conditioned.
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
    C : (q, k) array or sparse matrix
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
            worst = abs(C[soft]) @ reach + np.abs(c[soft])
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
        H = _gram(C, free_rows, free, winv)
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
            for _ in range(_HALVINGS):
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


def _gram(C, rows: np.ndarray, cols: np.ndarray, winv: np.ndarray) -> np.ndarray:
    """``C_rc W_c^-1 C_rc'`` (dense), for a dense or a sparse ``C``."""
    Cr = C[rows][:, cols]
    if sp.issparse(Cr):
        return np.asarray((Cr.multiply(winv[cols]) @ Cr.T).toarray())
    return (Cr * winv[cols]) @ Cr.T


def lexicographic_weights(
    B: np.ndarray, w: np.ndarray, priorities: np.ndarray | None = None
) -> np.ndarray:
    """The weights of the rows of ``B`` when they are met in least squares:
    :data:`LEXICOGRAPHIC_WEIGHT` times the largest effort weight, times each row's
    priority over the smallest, squared (all equal without ``priorities``), per unit-norm
    row (divided by the row's squared norm): a unit step of ``u`` along a row moves its
    residual by the row's norm, so the weight means the same whatever the row's units
    (the temperature row's norm is the members' speed spread, the potential's their
    spread: 1 to 100 and more apart)."""
    norms = np.sqrt(np.einsum("ij,ij->i", B, B))
    base = LEXICOGRAPHIC_WEIGHT * float(w.max()) / np.where(norms > 0, norms, 1.0) ** 2
    if priorities is None:
        return base
    return base * (priorities / priorities.min()) ** 2


def relaxed_solve(
    B: np.ndarray,
    nu: np.ndarray,
    w: np.ndarray,
    priorities: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    tol: float,
    y0: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, int] | None:
    """The box-bounded answer when ``B u = nu`` cannot hold: least squares by priority.

    1. If the box allows the highest-priority rows (by default the centre) alone, they
       are met exactly and the others in least squares:
       ``min 1/2 [u' W u + g |B_o u - nu_o|^2]`` s.t. ``B_top u = nu_top``
       (``g`` from :func:`lexicographic_weights`).
    2. Otherwise every row is met in weighted least squares, ``min 1/2 [u' W u +
       (B u - nu)' V (B u - nu)]`` (``V = gamma diag(priorities)^2``: QCAT's
       ``wls_alloc``), by the caller's exact primal active-set method: with weights
       ``10^6`` to ``10^8`` and few components off the box, that problem's dual is too
       ill-conditioned for its convergence test to pin ``u`` down.

    Returns
    -------
    (u, y, iterations) of step 1, or None (the top rows out of reach, or the dual did
    not converge): the caller then solves step 2.
    """
    m = B.shape[0]
    tols = np.full(m, 1e-9 * max(1.0, float(np.max(np.abs(nu)))))
    top = priorities >= priorities.max()
    if top.all():
        return None
    # Lexicographic: the top rows exact if the box allows them, the others in least
    # squares under them.
    gamma = np.where(top, np.inf, lexicographic_weights(B, w, priorities))
    sol = dual_solve(B, nu, m, w, lo, hi, gamma, y0, tol=np.where(top, 0.5 * tol, tols))
    if sol.status == "converged":
        return sol.u, sol.y, sol.iterations
    return None


def rows_dual(
    B: np.ndarray,
    nu: np.ndarray,
    w: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    G: np.ndarray,
    h: np.ndarray,
    tol: float,
    y0: np.ndarray | None = None,
) -> DualSolution:
    """The QP with rows, ``B u = nu`` and ``G u <= h`` hard in the box, by the dual with
    every row at once (rows that do not bind keep a zero multiplier and cost nothing):
    the optimum, or a proof that no ``u`` in the box meets both."""
    C, c = _stacked(B, nu, G, h)
    m, r = B.shape[0], G.shape[0]
    tols = np.concatenate([np.full(m, 0.5 * tol), np.full(r, 0.1 * TOLERANCES.row_tolerance(h))])
    start = None if y0 is None else np.concatenate([y0, np.zeros(r)])  # the box's multipliers
    return dual_solve(C, c, m, w, lo, hi, np.full(m + r, np.inf), start, tol=tols)


def _stacked(B, nu, G, h):
    """``C = [B; G]`` (sparse if ``G`` is) and ``c = [nu; h]``."""
    C = sp.vstack([sp.csr_matrix(B), G], format="csr") if sp.issparse(G) else np.vstack([B, G])
    return C, np.concatenate([nu, h])
