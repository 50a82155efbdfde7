"""Least-squares fits of (37) / (40), the conservative plane (38) and the paper's signs."""

from __future__ import annotations

from typing import Any

import numpy as np

from swarm_env.errors import InvalidValueError

__all__ = ["conservative_bound", "fit_linear", "predict", "residuals", "signs"]


def fit_linear(x: Any, y: Any) -> dict[str, Any]:
    """Least squares ``y ~ c0 + sum_i c_i x_i``.

    Parameters
    ----------
    x : (n, p) array
        Regressors (e.g. columns T, J).
    y : (n,) array
        Thresholds, N.

    Returns
    -------
    dict
        ``c0`` .. ``cp``, ``r2`` (coefficient of determination; 1 when y is constant
        and fitted exactly), ``max_residual`` (largest ``|y - yhat|``, N),
        ``rms_residual`` (N), ``n``.

    Raises
    ------
    InvalidValueError
        Fewer points than coefficients, mismatched shapes or non-finite data.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    n, p = x.shape
    if y.shape != (n,):
        raise InvalidValueError(f"y must have shape ({n},) to match x {x.shape}, got {y.shape}")
    if n < p + 1:
        raise InvalidValueError(
            f"need at least {p + 1} points to fit {p + 1} coefficients, got {n}"
        )
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise InvalidValueError("fit data must be finite")
    design = np.hstack([np.ones((n, 1)), x])
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    resid = y - design @ coef
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    ss_res = float(np.sum(resid**2))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else (1.0 if ss_res < 1e-12 else 0.0)
    out: dict[str, Any] = {f"c{i}": float(c) for i, c in enumerate(coef)}
    out.update(
        r2=r2,
        max_residual=float(np.max(np.abs(resid))),
        rms_residual=float(np.sqrt(ss_res / n)),
        n=n,
    )
    return out


def predict(coefficients: dict[str, float], x: Any) -> np.ndarray:
    """``c0 + sum_i c_i x_i`` for the rows of ``x`` ((n, p) or (p,)), N."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    p = x.shape[1]
    missing = [f"c{i}" for i in range(p + 1) if f"c{i}" not in coefficients]
    if missing:
        raise InvalidValueError(f"coefficients {missing} missing for {p} regressors")
    c = np.array([coefficients[f"c{i}"] for i in range(1, p + 1)])
    return coefficients["c0"] + x @ c


def residuals(coefficients: dict[str, float], x: Any, y: Any) -> np.ndarray:
    """``y - predict(coefficients, x)``, N."""
    return np.asarray(y, dtype=float) - predict(coefficients, x)


def conservative_bound(fit: dict[str, Any], x: Any, y: Any) -> dict[str, float]:
    """The fitted plane with c0 raised so that every ``y`` lies on or below it.

    Parameters
    ----------
    fit : dict
        From :func:`fit_linear` on the same regressors.
    x : (n, p) array
    y : (n,) array
        The values to cover, N.

    Returns
    -------
    dict
        ``c0`` .. ``cp`` and ``shift`` (how much c0 was raised, N, >= 0).
    """
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    p = x.shape[1]
    coeffs = {f"c{i}": float(fit[f"c{i}"]) for i in range(p + 1)}
    excess = residuals(coeffs, x, y)
    # A relative nudge keeps the points on or below the plane despite rounding.
    shift = max(0.0, float(excess.max()))
    shift += 1e-9 * max(1.0, abs(coeffs["c0"]) + shift)
    coeffs["c0"] += shift
    coeffs["shift"] = shift
    return coeffs


def signs(fit: dict[str, Any]) -> dict[str, bool]:
    """Does the fit grow with T and fall with J, as the paper's does?"""
    return {
        "grows_with_T": bool(fit["c1"] > 0),
        "falls_with_J": bool(fit["c2"] < 0),
        "matches_paper": bool(fit["c1"] > 0 and fit["c2"] < 0),
    }
