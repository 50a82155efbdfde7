"""The weighted pseudo-inverse allocation (32) and the small numerics every solver uses."""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

__all__ = ["pinv_solve", "residual", "row_scale", "tolerance", "within"]


def tolerance(tol: float, nu: np.ndarray) -> float:
    """Absolute equality tolerance ``tol * max(1, max|nu|)``."""
    return tol * max(1.0, float(np.max(np.abs(nu))))


def residual(B: np.ndarray, u: np.ndarray, nu: np.ndarray) -> float:
    """``max|B u - nu|``."""
    return float(np.max(np.abs(B @ u - nu)))


def row_scale(B: np.ndarray, rcond: float) -> tuple[np.ndarray, np.ndarray]:
    """Row norms of ``B`` (to normalise it) and a mask of its numerically zero rows
    (norm at most ``rcond`` times the largest), whose norm is replaced by 1."""
    s = np.sqrt(np.einsum("ij,ij->i", B, B))
    zero = s <= rcond * max(float(s.max()), np.finfo(float).tiny)
    s[zero] = 1.0
    return s, zero


def within(u: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Whether ``lo <= u <= hi`` elementwise."""
    return bool(np.all(u >= lo) and np.all(u <= hi))


def svd_tall(Bs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Thin SVD of ``Bs.T`` (``(k, m)``, tall): ``Bs.T = U diag(s) Vt``.

    LAPACK directly: about four times less overhead than ``numpy.linalg.svd`` on these
    tiny matrices.
    """
    U, s, Vt, info = lapack.dgesdd(Bs.T, full_matrices=0)
    if info != 0:  # pragma: no cover - LAPACK convergence failure is exceedingly rare
        Ub, s, Vtb = np.linalg.svd(Bs, full_matrices=False)
        U, Vt = Vtb.T, Ub.T
    return U, s, Vt


def pinv_solve(
    B: np.ndarray, nu: np.ndarray, dsqrt: np.ndarray | None, rcond: float
) -> tuple[np.ndarray, int]:
    """Weighted minimum-norm least-squares solution via SVD.

    Parameters
    ----------
    B : numpy.ndarray, shape (m, k)
    nu : numpy.ndarray, shape (m,)
    dsqrt : numpy.ndarray, shape (k,), or None
        ``W^-1/2`` diagonal (None for ``W = I``).
    rcond : float
        Singular values below ``rcond * s_max`` of ``B W^-1/2`` are dropped.

    Returns
    -------
    u : numpy.ndarray, shape (k,)
    rank : int
        Number of singular values kept.
    """
    Bs = B if dsqrt is None else B * dsqrt
    U, s, Vt = svd_tall(Bs)  # Bs' = U S V'  =>  pinv(Bs) = U S^-1 V'
    if s.size == 0 or s[0] <= 0.0:
        return np.zeros(B.shape[1]), 0
    rank = int(np.count_nonzero(s > rcond * s[0]))
    z = U[:, :rank] @ ((Vt[:rank] @ nu) / s[:rank])
    return (z if dsqrt is None else dsqrt * z), rank
