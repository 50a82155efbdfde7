"""Sliding-mode virtual controllers (19)-(27), as corrected in ``paper/ERRATA.md``.

The virtual input nu = (nu_c, nu_T, nu_J), (n + 2,), is what the output dynamics
see through B u:

    xbar'' = zeta + nu_c + (disturbance),  T' = (sigma+psi)/M + nu_T + ...,
    J''    = xi + nu_J + ...

Each law cancels the drift and drives its sliding variable s with
s' = -k sat(s / eps), ``sat`` the unit saturation (clip to [-1, 1]).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_env.core.model import SwarmEvaluation
from swarm_env.core.params import ControllerGains
from swarm_env.core.references import ReferenceSample

__all__ = ["SlidingController", "ControlOutput", "output_errors", "sat", "sliding_law"]


def sat(s: np.ndarray | float) -> np.ndarray:
    """Unit saturation: s clipped to [-1, 1]."""
    return np.clip(s, -1.0, 1.0)


@dataclass(frozen=True)
class ControlOutput:
    """One evaluation of the sliding laws.

    Attributes
    ----------
    nu : (n + 2,) array, virtual input (nu_c, nu_T, nu_J)
    sliding : (n + 2,) array, sliding variables (s_c, s_T, s_J)
    layers : (n + 2,) array, boundary-layer widths (eps_c, eps_T, eps_J)
    center_error : (n,) array, xbar - xbar_des (m)
    """

    nu: np.ndarray
    sliding: np.ndarray
    layers: np.ndarray
    center_error: np.ndarray

    @property
    def in_layer(self) -> np.ndarray:
        """(n + 2,) bool: each sliding variable inside its boundary layer."""
        return np.abs(self.sliding) <= self.layers


class SlidingController:
    """Center, temperature and potential sliding controllers.

    Parameters
    ----------
    gains : ControllerGains, optional
        Defaults documented in :class:`~swarm_env.core.params.ControllerGains`.
    """

    def __init__(self, gains: ControllerGains | None = None) -> None:
        self.gains = gains if gains is not None else ControllerGains()

    def compute(self, ev: SwarmEvaluation, ref: ReferenceSample) -> ControlOutput:
        """Virtual input nu at one state.

        Parameters
        ----------
        ev : SwarmEvaluation
            From :meth:`SwarmModel.evaluate` at the current state.
        ref : ReferenceSample
            The reference at the current time.
        """
        g = self.gains
        errors = output_errors(ev.outputs, ref)
        nu, sliding = sliding_law(g, errors, ev.drift, ref)
        n = nu.shape[0] - 2
        layers = np.empty(n + 2)
        layers[:n] = g.center_layer
        layers[n] = g.temperature_layer
        layers[n + 1] = g.potential_layer
        return ControlOutput(nu, sliding, layers, errors[0])


def output_errors(out: Any, ref: Any) -> tuple[Any, Any, Any, Any, Any]:
    """The output errors the laws use, on one swarm or a batch (leading axes).

    Parameters
    ----------
    out : SwarmOutputs or an object with the same fields
        ``center``, ``center_velocity`` (..., n); ``temperature``, ``potential``,
        ``potential_rate`` (...).
    ref : ReferenceSample or an object with the same fields
        ``center``, ``center_rate`` (..., n); ``temperature``, ``potential``,
        ``potential_rate`` (...).

    Returns
    -------
    tuple
        ``xbar - xbar_des`` and ``vbar - xbar_des'`` (..., n), m and m/s; ``T - T_des``,
        ``J - J_des``, ``J' - J_des'`` (...).
    """
    return (
        out.center - ref.center,
        out.center_velocity - ref.center_rate,
        out.temperature - ref.temperature,
        out.potential - ref.potential,
        out.potential_rate - ref.potential_rate,
    )


def sliding_law(
    gains: ControllerGains, errors: tuple, drift: np.ndarray, ref: Any
) -> tuple[np.ndarray, np.ndarray]:
    """The laws (19)-(27) on one swarm or a batch (any leading axes), as arrays.

    Parameters
    ----------
    gains : ControllerGains
    errors : tuple
        :func:`output_errors`: ``(e, e', T - T_des, J - J_des, J' - J_des')``.
    drift : (..., n + 2) array
        ``[zeta, (sigma + psi) / M, xi]``.
    ref : ReferenceSample or an object with its fields ``center_accel`` (..., n),
        ``temperature_rate`` and ``potential_accel`` (...)

    Returns
    -------
    nu : (..., n + 2) array
        (nu_c, nu_T, nu_J).
    sliding : (..., n + 2) array
        (s_c, s_T, s_J).
    """
    g = gains
    e, de, s_t, j_err, dj = errors
    n = np.shape(e)[-1]
    # center (19)-(20)
    s_c = de + g.center_lambda * e
    nu_c = -(drift[..., :n] + g.center_lambda * de - ref.center_accel) - g.center_gain * sat(
        s_c / g.center_layer
    )
    # temperature (22)-(23)
    nu_t = -(drift[..., n] - ref.temperature_rate) - g.temperature_gain * sat(
        s_t / g.temperature_layer
    )
    # potential (26)-(27), with the rate error J' - J_des' (ERRATA)
    s_j = dj + g.potential_lambda * j_err
    nu_j = -(drift[..., n + 1] + g.potential_lambda * dj - ref.potential_accel) - (
        g.potential_gain * sat(s_j / g.potential_layer)
    )
    batch = np.broadcast_shapes(np.shape(s_c)[:-1], np.shape(s_t), np.shape(s_j))
    nu = np.empty(batch + (n + 2,))
    nu[..., :n] = nu_c
    nu[..., n] = nu_t
    nu[..., n + 1] = nu_j
    sliding = np.empty(batch + (n + 2,))
    sliding[..., :n] = s_c
    sliding[..., n] = s_t
    sliding[..., n + 1] = s_j
    return nu, sliding
