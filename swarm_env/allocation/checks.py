"""Argument checks of the allocation: shapes, finiteness, bounds and inequality rows.

Every check raises :class:`~swarm_env.errors.InvalidValueError` (a ``ValueError``) whose
message names the argument, what it got and what is allowed.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from swarm_env.allocation.result import METHODS, AllocationResult
from swarm_env.errors import InvalidValueError


def as_matrix(B: object, name: str = "B", shape: tuple[int, int] | None = None) -> np.ndarray:
    """``B`` as a finite 2-D float array (of ``shape`` if given)."""
    expected = "(m, k)" if shape is None else f"(num_outputs, num_inputs) = {shape}"
    try:
        arr = np.asarray(B, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidValueError(f"{name} must be a real 2-D array of shape {expected}") from exc
    if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise InvalidValueError(
            f"{name} must be a 2-D array of shape {expected}; got shape {arr.shape}"
        )
    if shape is not None and arr.shape != shape:
        raise InvalidValueError(f"{name} must have shape {expected}; got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise InvalidValueError(f"{name} must be finite (it contains NaN or inf)")
    return arr


def as_vector(x: object, name: str, size: int, what: str = "m") -> np.ndarray:
    """``x`` as a finite float array of shape ``(size,)``."""
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidValueError(
            f"{name} must be a real array of shape ({what},) = ({size},)"
        ) from exc
    if arr.shape != (size,):
        raise InvalidValueError(
            f"{name} must have shape ({what},) = ({size},); got shape {arr.shape}"
        )
    if not np.isfinite(arr).all():
        raise InvalidValueError(f"{name} must be finite (it contains NaN or inf)")
    return arr


def as_positive(x: object, name: str, size: int, what: str) -> np.ndarray:
    """``x`` as a strictly positive finite array of shape ``(size,)``."""
    arr = as_vector(x, name, size, what)
    if not (arr > 0).all():
        raise InvalidValueError(f"{name} must be strictly positive; got min {arr.min()!r}")
    return arr


def _as_bound(x: object, name: str, k: int, default: float) -> np.ndarray:
    if x is None:
        return np.full(k, default)
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidValueError(
            f"{name} must be a scalar or an array of shape (k,) = ({k},)"
        ) from exc
    if arr.ndim == 0:
        value = float(arr)
        if value != value or value == -default:
            raise InvalidValueError(_bound_message(name, default))
        return np.full(k, value)
    if arr.shape != (k,):
        raise InvalidValueError(
            f"{name} must be a scalar or an array of shape (k,) = ({k},); got shape {arr.shape}"
        )
    if np.isnan(arr).any() or (arr == -default).any():
        raise InvalidValueError(_bound_message(name, default))
    return arr


def _bound_message(name: str, default: float) -> str:
    # lower = +inf (or upper = -inf) admits no u at all: a caller bug, not infeasibility.
    return f"{name} must not contain NaN or {-default} (use {default} for 'no bound')"


def as_bounds(lower: object, upper: object, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)`` arrays of shape ``(k,)`` with ``lo <= hi`` (``+-inf`` = no bound)."""
    lo = _as_bound(lower, "lower", k, -np.inf)
    hi = _as_bound(upper, "upper", k, np.inf)
    if (lo > hi).any():
        i = int(np.flatnonzero(lo > hi)[0])
        raise InvalidValueError(
            f"lower must be <= upper elementwise; lower[{i}] = {lo[i]!r} > upper[{i}] = {hi[i]!r}"
        )
    return lo, hi


def as_rows(G: object, h: object, k: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Inequality rows ``G u <= h``: ``G`` (r, k) finite (dense, or ``scipy.sparse``, kept
    sparse as CSR), ``h`` (r,) without NaN or -inf.

    Rows with ``h = +inf`` constrain nothing and are dropped; ``None`` is returned when no
    row is left (or none was given).
    """
    if G is None and h is None:
        return None
    if G is None or h is None:
        raise InvalidValueError("inequality rows need both G and h (G u <= h), or neither")
    try:
        if sp.issparse(G):  # CSR of floats as it is (a new matrix object costs ~10 us)
            csr = G.format == "csr" and G.dtype == np.float64
            g = G if csr else sp.csr_matrix(G, dtype=float)
        else:
            g = np.asarray(G, dtype=float)
        hv = np.asarray(h, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidValueError(f"G must be a real (r, k={k}) array and h a real (r,) one") from exc
    if g.ndim == 1 and g.size == k:
        g = g[None, :]
    hv = hv.reshape(-1) if hv.ndim == 0 else hv
    if g.ndim != 2 or g.shape[1] != k or hv.shape != (g.shape[0],):
        raise InvalidValueError(
            f"G must have shape (r, k) = (r, {k}) and h shape (r,); got {g.shape} and {hv.shape}"
        )
    if not np.isfinite(g.data if sp.issparse(g) else g).all():
        raise InvalidValueError("G must be finite (it contains NaN or inf)")
    if np.isnan(hv).any() or (hv == -np.inf).any():
        raise InvalidValueError("h must not contain NaN or -inf (use +inf for 'no limit')")
    keep = np.isfinite(hv)
    if not keep.any():
        return None
    if not keep.all():
        g, hv = g[np.flatnonzero(keep)], hv[keep]
    return g, hv


def dense(G: object) -> np.ndarray:
    """``G`` as a dense array (a ``scipy.sparse`` matrix is expanded)."""
    return G.toarray() if sp.issparse(G) else G


def check_method(method: str) -> None:
    """Raise unless ``method`` is one of :data:`~swarm_env.allocation.result.METHODS`."""
    if method not in METHODS:
        raise InvalidValueError(f"method must be one of {METHODS}; got {method!r}")


def replace_violation(result: AllocationResult, rows) -> AllocationResult:
    """``result`` with its ``inequality_violation`` measured on ``rows``."""
    viol = max(0.0, float(np.max(rows[0] @ result.u - rows[1])))
    return AllocationResult(
        result.u, result.status, result.residual, result.iterations, result.method,
        result.feasible, viol, result.shortfall,
    )  # fmt: skip


def as_row_ids(row_ids: object, h: object) -> np.ndarray | None:
    """Row ids (integers, one per row of ``h``) for the rows :func:`as_rows` keeps (those
    with a finite ``h``); None without ids."""
    if row_ids is None:
        return None
    ids, kept = _per_row(row_ids, h, "row_ids", "an integer array", "id", np.integer)
    return ids.astype(np.int64)[kept]


def as_row_priorities(row_priorities: object, h: object) -> np.ndarray | None:
    """Row priorities (finite numbers, one per row of ``h``) for the rows :func:`as_rows`
    keeps (those with a finite ``h``); None without priorities."""
    if row_priorities is None:
        return None
    pri, kept = _per_row(
        row_priorities, h, "row_priorities", "a real array", "priority", (np.integer, np.floating)
    )
    pri = pri.astype(float)
    if not np.isfinite(pri).all():
        raise InvalidValueError("row_priorities must be finite (they contain NaN or inf)")
    return pri[kept]


def _per_row(values, h, name: str, what: str, each: str, kind) -> tuple[np.ndarray, np.ndarray]:
    """``values`` as an array with one entry of dtype ``kind`` per row of ``h`` (else an
    error naming ``name``), and the mask of the rows :func:`as_rows` keeps."""
    hv = np.asarray(h, dtype=float).reshape(-1)
    arr = np.asarray(values)
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if arr.shape != hv.shape or not any(np.issubdtype(arr.dtype, k) for k in kinds):
        raise InvalidValueError(
            f"{name} must be {what} with one {each} per row of h ({hv.shape[0]}); "
            f"got dtype {arr.dtype} and shape {arr.shape}"
        )
    return arr, np.isfinite(hv)


def normalised_rows(rows: tuple[np.ndarray, np.ndarray] | None, *per_row: np.ndarray | None):
    """Rows scaled to unit norm (an exact reformulation); zero rows are kept only if
    they cannot hold (``0 <= h`` fails), as the least-violation LP must then see them.
    With ``per_row`` arrays (ids, priorities: one entry per row, or None), returns
    ``(rows, *those arrays for the rows kept)``."""
    out, keep = _normalised(rows)
    if not per_row:
        return out
    kept = [None if a is None or out is None else a if keep is None else a[keep] for a in per_row]
    return (out, *kept)


def _normalised(rows):
    """:func:`normalised_rows` and the indices of the rows it kept (None: all of them)."""
    if rows is None:
        return None, None
    G, h = rows
    if sp.issparse(G) and not G.has_canonical_format:  # duplicates would spoil the sums
        G = G.copy()
        G.sum_duplicates()
    # (sparse: per-row sums of squares straight from the CSR arrays; scipy's row sums and
    # diagonal products cost ten times the arithmetic at a few hundred rows)
    norms = _row_norms(G)
    zero = norms <= 1e-12 * max(1.0, float(norms.max(initial=0.0)))
    if not zero.any():
        if sp.issparse(G):
            data = G.data * np.repeat(1.0 / norms, np.diff(G.indptr))
            return (sp.csr_matrix((data, G.indices, G.indptr), shape=G.shape), h / norms), None
        return (G / norms[:, None], h / norms), None
    keep = np.flatnonzero(~zero | (h < 0))  # a zero row that cannot hold must be seen
    if keep.size == 0:
        return None, None
    norms = np.where(zero, 1.0, norms)[keep]
    G, h = G[keep], h[keep]
    if sp.issparse(G):
        data = G.data * np.repeat(1.0 / norms, np.diff(G.indptr))
        return (sp.csr_matrix((data, G.indices, G.indptr), shape=G.shape), h / norms), keep
    return (G / norms[:, None], h / norms), keep


def _row_norms(G) -> np.ndarray:
    """Euclidean norm of every row of ``G`` (dense, or CSR in canonical format)."""
    if not sp.issparse(G):
        return np.sqrt((G * G).sum(axis=1))
    rows_of = np.repeat(np.arange(G.shape[0]), np.diff(G.indptr))
    return np.sqrt(np.bincount(rows_of, weights=G.data * G.data, minlength=G.shape[0]))
