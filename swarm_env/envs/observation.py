"""The observation of the swarm envs: layout, scales and the sliding law read back from it.

The observation is *sufficient for the sliding controller*: every quantity the laws
(19)-(27) use at a control tick is in it (center error and rate, T and J errors, the
reference derivatives, the model's drift terms zeta, (sigma + psi)/M and xi), with the
episode's targets T_des, J_des (reset options may change them, and the reward uses
them) and the time features. The expert is therefore a function of the observation
(:func:`sliding_nu`), and the task is Markov in it. Nothing is clipped: values stay
as computed (in normal operation every entry is O(1); a diverging state can give
large ones), only non-finite values of a state the env is about to terminate on are
replaced (NaN -> 0, +-inf -> +-:data:`OBS_BOUND`), as are finite values beyond float32
(also to :data:`OBS_BOUND`).

Layout (n axes, M members; ``s_c, s_T, s_J`` the task's action scales, ``T*, J*`` its
default targets, ``L, V`` the members' rms distance and relative speed at them)::

    [0, n)               center error xbar - xbar_des            / 1 m
    [n, 2n)              its rate vbar - xbar_des'               / 1 m/s
    2n                   T - T_des                               / T*
    2n + 1               J - J_des                               / J*
    2n + 2               J' - J_des'                             / J*
    [2n + 3, 3n + 3)     xbar_des''                              / s_c
    3n + 3               T_des'                                  / s_T
    3n + 4               J_des''                                 / s_J
    [3n + 5, 4n + 5)     zeta, the center's drift                / s_c
    4n + 5               (sigma + psi) / M, T's drift            / s_T
    4n + 6               xi, J's drift                           / s_J
    4n + 7               T_des                                   / T*
    4n + 8               J_des                                   / J*
    4n + 9, 4n + 10      cos, sin of the phase w t
    4n + 11              t / 30 s
    4n + 12              10 N / U(t) (0 unbounded)
    [4n + 13, ...)       x_i - xbar, member-major (M n)          / L
    [..., 4n + 13 + 2Mn) v_i - vbar, member-major (M n)          / V
    [4n + 13 + 2Mn, 5n + 15 + 2Mn)
                         the sliding variables s_c = e' + lambda_c e (n), s_T = T - T_des,
                         s_J = (J - J_des)' + lambda_J (J - J_des), each divided by its
                         boundary-layer width eps (the laws saturate at |s / eps| = 1)

The last n + 2 entries repeat information of the first ones in the form the laws use it;
they are computed from the same raw values (:meth:`ObservationLayout.finish`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_env.core.params import ControllerGains
from swarm_env.core.sliding import output_errors, sliding_law
from swarm_env.envs.spec import BOUND_REF, EPISODE_SECONDS, TaskSpec

__all__ = ["OBS_BOUND", "ObservationLayout", "sliding_nu"]

#: Magnitude that replaces +-inf (and finite values beyond float32) in an observation.
OBS_BOUND = 1.0e6


@dataclass(frozen=True, eq=False)
class ObservationLayout:
    """Where each quantity sits in the observation, and its scale.

    Attributes
    ----------
    dim, num_members : int
    gain : (size,) array
        raw value * gain = observed value.
    length_scale, speed_scale : float
        L (m) and V (m/s).
    temperature_scale, potential_scale : float
        T* and J* (the task's default targets).
    action_scale : (n + 2,) array
        s_c (n entries), s_T, s_J.
    gains : ControllerGains
        The task's sliding-law gains (lambdas and layer widths of the sliding entries).
    """

    dim: int
    num_members: int
    gain: np.ndarray
    length_scale: float
    speed_scale: float
    temperature_scale: float
    potential_scale: float
    action_scale: np.ndarray
    gains: ControllerGains

    # slices and indices (n = dim)
    @property
    def size(self) -> int:
        """Length of the observation, 5n + 15 + 2Mn."""
        return 5 * self.dim + 15 + 2 * self.num_members * self.dim

    @property
    def center_error(self) -> slice:
        return slice(0, self.dim)

    @property
    def center_error_rate(self) -> slice:
        return slice(self.dim, 2 * self.dim)

    @property
    def temperature_error(self) -> int:
        return 2 * self.dim

    @property
    def potential_error(self) -> int:
        return 2 * self.dim + 1

    @property
    def potential_rate_error(self) -> int:
        return 2 * self.dim + 2

    @property
    def reference(self) -> slice:
        """xbar_des'', T_des', J_des'' (n + 2 entries)."""
        return slice(2 * self.dim + 3, 3 * self.dim + 5)

    @property
    def drift(self) -> slice:
        """zeta, (sigma + psi)/M, xi (n + 2 entries)."""
        return slice(3 * self.dim + 5, 4 * self.dim + 7)

    @property
    def targets(self) -> slice:
        """T_des, J_des."""
        return slice(4 * self.dim + 7, 4 * self.dim + 9)

    @property
    def phase(self) -> slice:
        return slice(4 * self.dim + 9, 4 * self.dim + 11)

    @property
    def time(self) -> int:
        return 4 * self.dim + 11

    @property
    def bound(self) -> int:
        return 4 * self.dim + 12

    @property
    def positions(self) -> slice:
        k = 4 * self.dim + 13
        return slice(k, k + self.num_members * self.dim)

    @property
    def velocities(self) -> slice:
        k = 4 * self.dim + 13 + self.num_members * self.dim
        return slice(k, k + self.num_members * self.dim)

    @property
    def sliding(self) -> slice:
        """s_c / eps_c (n), s_T / eps_T, s_J / eps_J."""
        k = 4 * self.dim + 13 + 2 * self.num_members * self.dim
        return slice(k, k + self.dim + 2)

    @classmethod
    def for_task(cls, task: TaskSpec) -> ObservationLayout:
        """The layout of ``task``'s envs (scales fixed from its default targets)."""
        p = task.params
        m, n = p.num_members, p.dim
        t_star, j_star = float(task.temperature_target), float(task.potential_target)
        length = math.sqrt(2.0 * j_star / float(p.potential_weights.sum()))
        speed = math.sqrt(2.0 * m * t_star / float(p.energy_weights.sum()))
        scale = np.asarray(task.action_scale, dtype=float).copy()
        layout = cls(n, m, np.ones(0), length, speed, t_star, j_star, scale, task.gains)
        gain = np.ones(layout.size)
        gain[layout.temperature_error] = 1.0 / t_star
        gain[layout.potential_error] = 1.0 / j_star
        gain[layout.potential_rate_error] = 1.0 / j_star
        gain[layout.reference] = 1.0 / scale
        gain[layout.drift] = 1.0 / scale
        gain[layout.targets] = (1.0 / t_star, 1.0 / j_star)
        gain[layout.positions] = 1.0 / length
        gain[layout.velocities] = 1.0 / speed
        g = task.gains
        gain[layout.sliding] = 1.0 / np.array(
            [g.center_layer] * n + [g.temperature_layer, g.potential_layer]
        )
        gain.flags.writeable = False
        scale.flags.writeable = False
        object.__setattr__(layout, "gain", gain)
        return layout

    def names(self) -> list[str]:
        """One name per entry."""
        n, m = self.dim, self.num_members
        axes = [f"x{k}" for k in range(n)]
        names = [f"center_error_{a}" for a in axes]
        names += [f"center_error_rate_{a}" for a in axes]
        names += ["temperature_error", "potential_error", "potential_rate_error"]
        names += [f"ref_center_accel_{a}" for a in axes]
        names += ["ref_temperature_rate", "ref_potential_accel"]
        names += [f"drift_center_{a}" for a in axes]
        names += ["drift_temperature", "drift_potential"]
        names += ["temperature_target", "potential_target"]
        names += ["phase_cos", "phase_sin", "episode_time", "bound_inverse"]
        names += [f"member{i}_rel_position_{a}" for i in range(m) for a in axes]
        names += [f"member{i}_rel_velocity_{a}" for i in range(m) for a in axes]
        names += [f"sliding_center_{a}" for a in axes]
        names += ["sliding_temperature", "sliding_potential"]
        return names

    def observe(
        self,
        out: Any,
        drift: np.ndarray,
        ref: Any,
        targets: Any,
        x: np.ndarray,
        v: np.ndarray,
        t: Any,
        phase_rate: float,
        bound: Any,
    ) -> np.ndarray:
        """The observation of one swarm or a batch (a leading axis N on every argument).

        Parameters
        ----------
        out : SwarmOutputs or an object with its fields
            ``center``, ``center_velocity`` (..., n); ``temperature``, ``potential``,
            ``potential_rate`` (...).
        drift : (..., n + 2) array
            The model's drift terms.
        ref : ReferenceSample or an object with its fields
            The reference at ``t`` (arrays (..., n) and scalars or (...) arrays).
        targets : (..., 2) array or pair
            The episode's T_des, J_des.
        x, v : (..., M, n) arrays
            Member positions (m) and velocities (m/s).
        t : float or (...) array, s
        phase_rate : float, rad/s
        bound : float, (...) array or None
            U(t), N (None when unbounded).

        Returns
        -------
        (..., size) float32 array
        """
        n = self.dim
        batch = np.shape(t)
        obs = np.empty(batch + (self.size,))  # raw values, scaled by finish()
        (
            obs[..., :n],
            obs[..., n : 2 * n],
            obs[..., 2 * n],
            obs[..., 2 * n + 1],
            obs[..., 2 * n + 2],
        ) = output_errors(out, ref)
        obs[..., 2 * n + 3 : 3 * n + 3] = ref.center_accel
        obs[..., 3 * n + 3] = ref.temperature_rate
        obs[..., 3 * n + 4] = ref.potential_accel
        obs[..., self.drift] = drift
        obs[..., self.targets] = targets
        phase = phase_rate * t
        obs[..., self.phase.start] = np.cos(phase)
        obs[..., self.phase.start + 1] = np.sin(phase)
        obs[..., self.time] = t / EPISODE_SECONDS
        obs[..., self.bound] = 0.0 if bound is None else BOUND_REF / bound
        obs[..., self.positions] = (x - out.center[..., None, :]).reshape(batch + (-1,))
        obs[..., self.velocities] = (v - out.center_velocity[..., None, :]).reshape(batch + (-1,))
        return self.finish(obs)

    def finish(self, raw: np.ndarray) -> np.ndarray:
        """Fill the sliding entries, scale raw values (last axis = entries) in place and
        return them as float32. Every other entry must hold its raw value."""
        n, g = self.dim, self.gains
        k = self.sliding.start
        raw[..., k : k + n] = raw[..., n : 2 * n] + g.center_lambda * raw[..., :n]
        raw[..., k + n] = raw[..., 2 * n]
        raw[..., k + n + 1] = raw[..., 2 * n + 2] + g.potential_lambda * raw[..., 2 * n + 1]
        raw *= self.gain
        if not np.isfinite(raw).all():
            # a state the env is about to terminate on must still observe finitely
            np.nan_to_num(raw, copy=False, nan=0.0, posinf=OBS_BOUND, neginf=-OBS_BOUND)
        np.clip(raw, -OBS_BOUND, OBS_BOUND, out=raw)  # float32 range; O(1) in operation
        return raw.astype(np.float32)


def sliding_nu(obs: np.ndarray, layout: ObservationLayout, gains: ControllerGains) -> np.ndarray:
    """The sliding laws (19)-(27) evaluated on observations.

    Parameters
    ----------
    obs : (..., size) array
        Observations of envs with ``layout`` (any leading batch shape).
    layout : ObservationLayout
    gains : ControllerGains
        The task's controller gains.

    Returns
    -------
    (..., n + 2) float64 array
        nu = (nu_c, nu_T, nu_J): what :class:`~swarm_env.core.sliding.SlidingController`
        computes at the observed state, up to the observation's float32 rounding.
    """
    o = np.asarray(obs, dtype=np.float64)
    n = layout.dim
    ref = o[..., layout.reference] * layout.action_scale
    errors = (
        o[..., layout.center_error],
        o[..., layout.center_error_rate],
        o[..., layout.temperature_error] * layout.temperature_scale,
        o[..., layout.potential_error] * layout.potential_scale,
        o[..., layout.potential_rate_error] * layout.potential_scale,
    )
    derivatives = _ReferenceDerivatives(ref[..., :n], ref[..., n], ref[..., n + 1])
    drift = o[..., layout.drift] * layout.action_scale
    return sliding_law(gains, errors, drift, derivatives)[0]


@dataclass(frozen=True)
class _ReferenceDerivatives:
    """The reference derivatives the laws read, as observed."""

    center_accel: np.ndarray
    temperature_rate: np.ndarray
    potential_accel: np.ndarray
