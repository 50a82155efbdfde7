"""The swarm model of Section II: dynamics (1)-(4), outputs (5)-(8), effectiveness (30).

States are ``x, v``: (M, n) arrays of member positions (m) and velocities (m/s).
Inputs ``u`` are (M, n) forces, or flat member-major (n M,) vectors as in (9).

One linear map carries the whole output layer. With member accelerations ``a``
(M, n), the output derivatives are

    [xbar'', T', J''] = L(x, v) a + [0, 0, sum_i alpha_i |v_i - vbar|^2],

with member blocks ``L_c = (wbar_i / Wbar) I``, ``L_T = (wtil_i v_i - (Wtil/Wbar) wbar_i
vbar) / M`` and ``L_J = alpha_i (x_i - xbar) - wbar_i chi``. The effectiveness matrix is
``B = L G`` (columns scaled by g_i = h_i / m_i) and the drift terms zeta, (sigma+psi)/M
and xi of (21), (24)-(25), (28) are ``L`` applied to the input-free acceleration, so
the drift and ``B`` cannot disagree (see ``paper/ERRATA.md`` for why the printed
(10), (24) and (25) are not used).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm_env.core import kernels
from swarm_env.core.params import SwarmParams
from swarm_env.errors import CoincidentMembersError, InvalidTypeError, InvalidValueError

__all__ = ["SwarmModel", "SwarmOutputs", "SwarmEvaluation", "CoincidentMembersError"]


@dataclass(frozen=True)
class SwarmOutputs:
    """Swarm outputs of eq. (5)-(8).

    Attributes
    ----------
    center : (n,) array, m
    center_velocity : (n,) array, m/s
    temperature : float, T = (E_k - E_b) / M
    potential : float, J = 1/2 sum alpha_i |x_i - xbar|^2
    potential_rate : float, dJ/dt
    """

    center: np.ndarray
    center_velocity: np.ndarray
    temperature: float
    potential: float
    potential_rate: float


@dataclass(frozen=True)
class SwarmEvaluation:
    """Everything the controller and allocation need at one state, computed once.

    Attributes
    ----------
    outputs : SwarmOutputs
    interaction : (M, n) array, u_in of eq. (3)
    drift : (n + 2,) array, [xbar'', T', J''] at u = 0, d = 0
    effectiveness : (n + 2, n M) array, B of eq. (30)
    min_distance : float, smallest distance between two members, m
    """

    outputs: SwarmOutputs
    interaction: np.ndarray
    drift: np.ndarray
    effectiveness: np.ndarray
    min_distance: float


class SwarmModel:
    """Heterogeneous energetic swarm, eq. (1)-(8), vectorised over members and pairs.

    Parameters
    ----------
    params : SwarmParams

    Notes
    -----
    Coincident members raise :class:`CoincidentMembersError` (naming the pair)
    rather than producing inf/NaN: the repulsion is unbounded there, and a
    rollout that reaches it has already failed.
    """

    def __init__(self, params: SwarmParams) -> None:
        if not isinstance(params, SwarmParams):
            raise InvalidTypeError(f"params must be a SwarmParams, got {type(params).__name__}")
        self.params = params
        p = params
        self.num_members = p.num_members
        self.dim = p.dim
        self.gain = p.input_gain / p.mass  # g_i = h_i / m_i
        self.damping_rate = p.damping / p.mass  # b_i / m_i
        self.wbar = p.center_weights
        self.wtil = p.energy_weights
        self.alpha = p.potential_weights
        self.wbar_sum = float(self.wbar.sum())
        self.wtil_sum = float(self.wtil.sum())
        self._wbar_n = self.wbar / self.wbar_sum
        self._offdiag = ~np.eye(self.num_members, dtype=bool)

    # ------------------------------------------------------------------ checks
    def _check_state(self, name: str, arr: np.ndarray) -> np.ndarray:
        arr = np.asarray(arr, dtype=float)
        shape = (self.num_members, self.dim)
        if arr.shape != shape:
            if arr.shape == (self.num_members * self.dim,):
                return arr.reshape(shape)
            raise InvalidValueError(
                f"{name} must have shape {shape} (num_members, dim), got {arr.shape}"
            )
        return arr

    # ---------------------------------------------------------------- dynamics
    def interaction(self, x: np.ndarray) -> np.ndarray:
        """Repulsion-attraction force u_in of eq. (3)-(4).

        u_in_i = sum_{j != i} (A / r_ij^2 - B / r_ij) (x_i - x_j).

        Parameters
        ----------
        x : (M, n) array, m

        Returns
        -------
        (M, n) array, N (per unit input gain)
        """
        return self._interaction(self._check_state("x", x))[0]

    def _interaction(self, x: np.ndarray) -> tuple[np.ndarray, float]:
        """u_in and the smallest pair distance (m) at ``x`` (validated (M, n))."""
        if self.num_members >= kernels.KERNEL_FROM and kernels.available():
            u_in, r2_min = kernels.pair_interaction(
                x, self.params.repulsion, self.params.attraction
            )
            if r2_min > 0.0:
                return u_in, math.sqrt(r2_min)
        diff = x[:, None, :] - x[None, :, :]
        r2 = np.einsum("ijk,ijk->ij", diff, diff)
        # an infinite self-distance gives a zero self-coefficient and leaves the minimum
        # to the pairs
        r2.flat[:: self.num_members + 1] = np.inf
        r2_min = r2.min()
        if not r2_min > 0.0:  # also False for NaN
            if not np.all(np.isfinite(x)):
                raise InvalidValueError(f"x must be finite, got non-finite positions {x.tolist()}")
            i, j = np.argwhere((r2 <= 0.0) & self._offdiag)[0]
            raise CoincidentMembersError(
                f"members {i} and {j} coincide at {x[i].tolist()}: the repulsion "
                "A / r^2 is undefined for r = 0; give members distinct positions"
            )
        r = np.sqrt(r2)
        coef = self.params.repulsion / r2 - self.params.attraction / r
        # sum_j c_ij (x_i - x_j) = x_i sum_j c_ij - (c x)_i, no (M, M, n) product needed
        return x * coef.sum(axis=1)[:, None] - coef @ x, float(np.sqrt(r2_min))

    def interaction_rate(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Time derivative of u_in along the motion, (M, n), N/s.

        d/dt u_in_i = sum_{j != i} [c_ij dv_ij + (c'(r_ij) / r_ij) (dx_ij . dv_ij) dx_ij],
        c(r) = A / r^2 - B / r, c'(r) / r = -2 A / r^4 + B / r^3 (dx = x_i - x_j,
        dv = v_i - v_j).
        """
        x = self._check_state("x", x)
        v = self._check_state("v", v)
        A, B = self.params.repulsion, self.params.attraction
        if self.num_members >= kernels.KERNEL_FROM and kernels.available():
            return kernels.pair_interaction_rate(x, v, A, B)
        dx = x[:, None, :] - x[None, :, :]
        dv = v[:, None, :] - v[None, :, :]
        r2 = np.einsum("ijk,ijk->ij", dx, dx)
        r2.flat[:: self.num_members + 1] = np.inf  # no self-term
        inv_r2 = 1.0 / r2
        inv_r = np.sqrt(inv_r2)
        c = A * inv_r2 - B * inv_r
        q = (B * inv_r - 2.0 * A * inv_r2) * inv_r2 * np.einsum("ijk,ijk->ij", dx, dv)
        return np.einsum("ij,ijk->ik", c, dv) + np.einsum("ij,ijk->ik", q, dx)

    def acceleration(
        self,
        x: np.ndarray,
        v: np.ndarray,
        u: np.ndarray | None = None,
        disturbance: np.ndarray | None = None,
        *,
        interaction: np.ndarray | None = None,
    ) -> np.ndarray:
        """Member accelerations of eq. (1): (h (u_in + u) - b v + d) / m.

        Parameters
        ----------
        x, v : (M, n) arrays, m and m/s
        u : (M, n) or (n M,) array, optional, control forces
        disturbance : (M, n) or (n M,) array, optional, d_i(t) in N
        interaction : (M, n) array, optional
            u_in at ``x`` if already computed (e.g. by :meth:`evaluate`), to skip the
            O(M^2) pair sum.

        Returns
        -------
        (M, n) array, m/s^2
        """
        v = self._check_state("v", v)
        force = self.interaction(x) if interaction is None else interaction
        if u is not None:
            force = force + self._check_state("u", u)
        acc = self.gain[:, None] * force - self.damping_rate[:, None] * v
        if disturbance is not None:
            acc = acc + self._check_state("disturbance", disturbance) / self.params.mass[:, None]
        return acc

    # ----------------------------------------------------------------- outputs
    def outputs(self, x: np.ndarray, v: np.ndarray) -> SwarmOutputs:
        """Swarm center, temperature and potential, eq. (5)-(8)."""
        x = self._check_state("x", x)
        v = self._check_state("v", v)
        return self._outputs(x, v)[0]

    def _outputs(self, x: np.ndarray, v: np.ndarray):
        xbar = self._wbar_n @ x
        vbar = self._wbar_n @ v
        dx = x - xbar
        dv = v - vbar
        e_k = 0.5 * float(self.wtil @ np.einsum("ij,ij->i", v, v))
        e_b = 0.5 * self.wtil_sum * float(vbar @ vbar)
        temperature = (e_k - e_b) / self.num_members
        potential = 0.5 * float(self.alpha @ np.einsum("ij,ij->i", dx, dx))
        potential_rate = float(self.alpha @ np.einsum("ij,ij->i", dx, dv))
        out = SwarmOutputs(xbar, vbar, temperature, potential, potential_rate)
        return out, dx, dv

    def _output_map(self, v: np.ndarray, out: SwarmOutputs, dx: np.ndarray) -> np.ndarray:
        """L(x, v) of the module docstring: (n + 2, n M) map from accelerations."""
        m, n = self.num_members, self.dim
        lmap = np.zeros((n + 2, m, n))
        lmap[np.arange(n), :, np.arange(n)] = self._wbar_n
        lmap[n] = (
            self.wtil[:, None] * v
            - (self.wtil_sum / self.wbar_sum) * self.wbar[:, None] * out.center_velocity
        ) / m
        chi = self.alpha @ dx / self.wbar_sum  # (29)
        lmap[n + 1] = self.alpha[:, None] * dx - self.wbar[:, None] * chi
        return lmap.reshape(n + 2, m * n)

    def effectiveness(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Control effectiveness B of eq. (30), (n + 2, n M), member-major columns (9)."""
        return self.evaluate(x, v).effectiveness

    def output_drift(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """[xbar'', T', J''] at u = 0 with no disturbance: [zeta, (sigma+psi)/M, xi]."""
        return self.evaluate(x, v).drift

    def evaluate(self, x: np.ndarray, v: np.ndarray) -> SwarmEvaluation:
        """Outputs, interaction, drift and B at one state, sharing the intermediate terms.

        Parameters
        ----------
        x, v : (M, n) arrays, m and m/s
        """
        x = self._check_state("x", x)
        v = self._check_state("v", v)
        out, dx, dv = self._outputs(x, v)
        u_in, min_distance = self._interaction(x)
        lmap = self._output_map(v, out, dx)
        acc_free = self.gain[:, None] * u_in - self.damping_rate[:, None] * v
        drift = lmap @ acc_free.reshape(-1)
        drift[-1] += float(self.alpha @ np.einsum("ij,ij->i", dv, dv))
        effectiveness = lmap * np.repeat(self.gain, self.dim)[None, :]
        return SwarmEvaluation(out, u_in, drift, effectiveness, min_distance)
