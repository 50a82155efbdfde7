"""The swarm model and pinv allocation on a batch of N swarms as arrays.

Batched counterparts of :class:`~swarm_env.core.model.SwarmModel` (outputs, interaction,
drift, B) and of the pseudo-inverse allocation, with the same formulas in the same order,
for :class:`~swarm_env.envs.vector.PointMassVectorEnv` (the sliding laws, the RK4 step,
the observation and the reward it shares with the single env as functions that take a
batch). Every array has a leading batch axis N: states ``(N, M, n)``, outputs ``(N, n)``
or ``(N,)``, B ``(N, n + 2, n M)``. Tests hold them to the single-swarm versions
(``tests/test_vector_env.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm_env.core.params import SwarmParams

__all__ = ["BatchedEvaluation", "BatchedSwarmModel", "batched_pinv"]


@dataclass
class BatchedEvaluation:
    """:class:`~swarm_env.core.model.SwarmEvaluation` of N swarms (fields batched).

    ``r2_min`` is the smallest squared pair distance; ``coincident`` marks swarms where
    it is not > 0 (the single model raises there), whose other fields are meaningless.
    """

    center: np.ndarray  # (N, n)
    center_velocity: np.ndarray  # (N, n)
    temperature: np.ndarray  # (N,)
    potential: np.ndarray  # (N,)
    potential_rate: np.ndarray  # (N,)
    interaction: np.ndarray  # (N, M, n)
    drift: np.ndarray  # (N, n + 2)
    effectiveness: np.ndarray  # (N, n + 2, n M)
    min_distance: np.ndarray  # (N,)
    coincident: np.ndarray  # (N,) bool


class BatchedSwarmModel:
    """Eq. (1)-(8) and (30) for N swarms sharing one :class:`SwarmParams`."""

    def __init__(self, params: SwarmParams) -> None:
        p = params
        self.params = p
        self.num_members, self.dim = p.num_members, p.dim
        self.gain = p.input_gain / p.mass
        self.damping_rate = p.damping / p.mass
        self.mass = p.mass
        self.wbar, self.wtil, self.alpha = p.center_weights, p.energy_weights, p.potential_weights
        self.wbar_sum = float(self.wbar.sum())
        self.wtil_sum = float(self.wtil.sum())
        self._wbar_n = self.wbar / self.wbar_sum
        self._gain_cols = np.repeat(self.gain, self.dim)
        m = self.num_members
        self._self_inf = np.where(np.eye(m, dtype=bool), np.inf, 0.0)

    def interaction(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """u_in (N, M, n) and the smallest squared pair distance (N,) at ``x``.

        Call under ``np.errstate(divide="ignore", invalid="ignore")`` when members may
        coincide (their r^2 = 0 gives inf / NaN there, flagged by ``r2_min <= 0``).
        """
        diff = x[:, :, None, :] - x[:, None, :, :]
        # + inf on the diagonal: the self-distance drops out, as in SwarmModel
        r2 = np.einsum("bijk,bijk->bij", diff, diff) + self._self_inf
        r2_min = r2.min(axis=(1, 2))
        r = np.sqrt(r2)
        coef = self.params.repulsion / r2 - self.params.attraction / r
        u_in = x * coef.sum(axis=2)[:, :, None] - coef @ x
        return u_in, r2_min

    def acceleration(
        self,
        x: np.ndarray,
        v: np.ndarray,
        u: np.ndarray,
        disturbance: np.ndarray | None,
        interaction: np.ndarray | None = None,
    ) -> np.ndarray:
        """(h (u_in + u) - b v + d) / m, (N, M, n); ``disturbance`` (N, 1 or M, n) or None."""
        force = self.interaction(x)[0] if interaction is None else interaction
        force = force + u
        acc = self.gain[:, None] * force - self.damping_rate[:, None] * v
        if disturbance is not None:
            acc = acc + disturbance / self.mass[:, None]
        return acc

    def evaluate(self, x: np.ndarray, v: np.ndarray) -> BatchedEvaluation:
        """Outputs, interaction, drift and B at ``(x, v)``, each (N, M, n).

        Every sum is the same kind of BLAS call as in :meth:`SwarmModel.evaluate`
        (``matmul`` for its ``@``, ``vecdot`` for its 1-D dot products), so the results
        agree with it bit for bit where the BLAS kernels do.
        """
        n_env, m, n = x.shape
        xbar = np.matmul(self._wbar_n, x)
        vbar = np.matmul(self._wbar_n, v)
        dx = x - xbar[:, None, :]
        dv = v - vbar[:, None, :]
        e_k = 0.5 * np.vecdot(np.einsum("bij,bij->bi", v, v), self.wtil)
        e_b = 0.5 * self.wtil_sum * np.vecdot(vbar, vbar)
        temperature = (e_k - e_b) / m
        potential = 0.5 * np.vecdot(np.einsum("bij,bij->bi", dx, dx), self.alpha)
        potential_rate = np.vecdot(np.einsum("bij,bij->bi", dx, dv), self.alpha)
        u_in, r2_min = self.interaction(x)
        coincident = ~(r2_min > 0.0)
        # L(x, v), (N, n + 2, M, n)
        lmap = np.zeros((n_env, n + 2, m, n))
        lmap[:, np.arange(n), :, np.arange(n)] = self._wbar_n
        lmap[:, n] = (
            self.wtil[:, None] * v
            - (self.wtil_sum / self.wbar_sum) * self.wbar[:, None] * vbar[:, None, :]
        ) / m
        chi = np.matmul(self.alpha, dx) / self.wbar_sum
        lmap[:, n + 1] = self.alpha[:, None] * dx - self.wbar[:, None] * chi[:, None, :]
        lmap = lmap.reshape(n_env, n + 2, m * n)
        acc_free = self.gain[:, None] * u_in - self.damping_rate[:, None] * v
        drift = np.matmul(lmap, acc_free.reshape(n_env, m * n, 1))[:, :, 0]
        drift[:, -1] += np.vecdot(np.einsum("bij,bij->bi", dv, dv), self.alpha)
        effectiveness = lmap * self._gain_cols
        min_distance = np.sqrt(r2_min)
        return BatchedEvaluation(
            xbar,
            vbar,
            temperature,
            potential,
            potential_rate,
            u_in,
            drift,
            effectiveness,
            min_distance,
            coincident,
        )


def batched_pinv(
    B: np.ndarray, nu: np.ndarray, rcond: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-norm ``u = pinv(B) nu`` for N full-rank B, by SVD as the single allocator.

    The SVD of each ``B'`` (LAPACK ``gesdd``, batched) and the products are the ones
    of :func:`swarm_env.allocation.allocate` (``method="pinv"``) and of the
    :class:`~swarm_env.allocation.QPAllocator` fast path.

    Parameters
    ----------
    B : (N, m, k) array
    nu : (N, m) array
    rcond : float
        Singular values below ``rcond`` times the largest make a swarm rank deficient.

    Returns
    -------
    u : (N, k) array
        Zero where ``ok`` is False.
    residual : (N,) array, max |B u - nu|
    ok : (N,) bool array
        B has full rank m (elsewhere the caller uses the single allocator).
    """
    n_env = B.shape[0]
    ok = np.isfinite(B).all(axis=(1, 2))
    u = np.zeros((n_env, B.shape[2]))
    if ok.any():
        Bt = np.swapaxes(B, 1, 2)
        if not ok.all():
            Bt = np.where(ok[:, None, None], Bt, 0.0)
        U, s, Vt = np.linalg.svd(Bt, full_matrices=False)
        ok &= s[:, -1] > rcond * s[:, 0]
        # column-major slices, as scipy's LAPACK returns them: the same BLAS kernels
        z = np.matmul(_fortran(Vt), nu[:, :, None])[:, :, 0] / s
        u = np.matmul(_fortran(U), z[:, :, None])[:, :, 0]
        u[~ok] = 0.0
    residual = np.abs(np.matmul(B, u[:, :, None])[:, :, 0] - nu).max(axis=1)
    return u, residual, ok


def _fortran(a: np.ndarray) -> np.ndarray:
    """``a`` (N, r, c) with every (r, c) slice column-major (same values)."""
    return np.ascontiguousarray(np.swapaxes(a, 1, 2)).swapaxes(1, 2)
