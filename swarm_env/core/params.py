"""Validated, frozen parameter sets.

Every number the paper leaves open (its reference [7] is not available) is chosen
here, once, with its reason. Changing a run means building a new dataclass with
:func:`dataclasses.replace`; nothing is mutated in place.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_env.errors import InvalidValueError
from swarm_env.validation import integer, positive_float

__all__ = ["SwarmParams", "ControllerGains"]


def _per_member(name: str, value: Any, num_members: int, *, positive: bool) -> np.ndarray:
    """Broadcast a scalar or length-M value to a read-only (M,) float array."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(num_members, float(arr))
    elif arr.shape != (num_members,):
        raise InvalidValueError(
            f"{name} must be a scalar or an array of length num_members={num_members}, "
            f"got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidValueError(f"{name} must be finite, got {arr.tolist()}")
    if positive and np.any(arr <= 0):
        raise InvalidValueError(f"{name} must be > 0 for every member, got {arr.tolist()}")
    if not positive and np.any(arr < 0):
        raise InvalidValueError(f"{name} must be >= 0 for every member, got {arr.tolist()}")
    arr = arr.copy()
    arr.flags.writeable = False
    return arr


def _nonneg_scalar(name: str, value: Any, *, positive: bool = False) -> float:
    return positive_float(name, value, allow_zero=not positive)


_PER_MEMBER = (
    "mass",
    "input_gain",
    "damping",
    "center_weights",
    "energy_weights",
    "potential_weights",
)


@dataclass(frozen=True)
class SwarmParams:
    """Physical parameters of the swarm model, eq. (1)-(8).

    Per-member fields accept a scalar or a length-``num_members`` array and are
    stored as read-only ``(M,)`` float arrays.

    Parameters
    ----------
    num_members : int
        M >= 2.
    dim : int
        Space dimension n >= 1.
    mass : float or (M,) array
        m_i > 0, kilograms.
    input_gain : float or (M,) array
        h_i > 0, the control coefficient of eq. (1).
    damping : float or (M,) array
        b_i >= 0, viscous damping, N s/m.
    repulsion : float
        A >= 0 of eq. (4): repulsion A / r^2 (force magnitude A / r).
    attraction : float
        B >= 0 of eq. (4): attraction B / r (constant force magnitude B).
        A pair is in equilibrium at r = A / B.
    center_weights : float or (M,) array
        wbar_i >= 0 with a positive sum, eq. (5).
    energy_weights : float or (M,) array
        wtilde_i >= 0, eq. (7).
    potential_weights : float or (M,) array
        alpha_i >= 0, eq. (8).

    Defaults (A = 10, B = 2, m = h = 1, b = 0.5) put pairs in equilibrium 5 m
    apart, with a repulsion strong enough (A / r - B = 18 N at r = 0.5 m) that
    members carrying robots 0.5 m across do not collide at T = 1 (closest pass
    about 0.85 m over seeds 0-6 of ``wmr-circle``), and keep the paper's bounds
    of 17 and 25 plausible (see the README's results).
    """

    num_members: int = 6
    dim: int = 2
    mass: Any = 1.0
    input_gain: Any = 1.0
    damping: Any = 0.5
    repulsion: float = 10.0
    attraction: float = 2.0
    center_weights: Any = 1.0
    energy_weights: Any = 1.0
    potential_weights: Any = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "num_members", integer("num_members", self.num_members, 2))
        object.__setattr__(self, "dim", integer("dim", self.dim, 1))
        setf = object.__setattr__
        m = self.num_members
        setf(self, "mass", _per_member("mass", self.mass, m, positive=True))
        setf(self, "input_gain", _per_member("input_gain", self.input_gain, m, positive=True))
        setf(self, "damping", _per_member("damping", self.damping, m, positive=False))
        setf(self, "repulsion", _nonneg_scalar("repulsion", self.repulsion))
        setf(self, "attraction", _nonneg_scalar("attraction", self.attraction))
        for name in ("center_weights", "energy_weights", "potential_weights"):
            setf(self, name, _per_member(name, getattr(self, name), m, positive=False))
        if self.center_weights.sum() <= 0:
            raise InvalidValueError(
                f"center_weights must have a positive sum, got {self.center_weights.tolist()}"
            )

    @property
    def equilibrium_distance(self) -> float:
        """Pair distance A / B where repulsion balances attraction (inf if B = 0)."""
        return self.repulsion / self.attraction if self.attraction > 0 else math.inf

    def with_members(self, num_members: int) -> SwarmParams:
        """The same parameters for another member count.

        Uniform per-member fields carry over as scalars; heterogeneous ones cannot
        be resized and raise ``ValueError``.
        """
        if num_members == self.num_members:
            return self
        changes: dict[str, Any] = {"num_members": num_members}
        for name in _PER_MEMBER:
            val = getattr(self, name)
            if np.ptp(val) > 0:
                raise InvalidValueError(
                    f"{name} differs between members, so it cannot be resized from "
                    f"{self.num_members} to {num_members} members; pass a new SwarmParams"
                )
            changes[name] = float(val[0])
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary of the parameters."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            val = getattr(self, f.name)
            if isinstance(val, np.ndarray):
                out[f.name] = val.tolist() if np.ptp(val) > 0 else float(val[0])
            else:
                out[f.name] = val
        return out


@dataclass(frozen=True)
class ControllerGains:
    """Gains and boundary layers of the sliding controllers (19)-(27).

    The paper's values are in its unavailable reference [7]; these are ours.
    Each sliding variable s obeys s' = -k sat(s / eps) (plus disturbance) near
    the manifold, so it reaches the layer |s| <= eps in at most |s(0)| / k
    seconds when k exceeds the disturbance bound on that channel.

    Parameters
    ----------
    center_lambda : float
        lambda_c > 0 of (19), 1/s: the rate at which the center error decays on the
        sliding surface.
    center_gain : float
        k_c > 0 of (20), m/s^2.
    center_layer : float
        eps_c > 0, boundary layer of the center surface, m/s.
    temperature_gain : float
        k_T > 0 of (23), temperature units per second.
    temperature_layer : float
        eps_T > 0, boundary layer of s_T = T - T_des.
    potential_lambda : float
        lambda_J > 0 of (26), 1/s.
    potential_gain : float
        k_J > 0 of (27).
    potential_layer : float
        eps_J > 0, boundary layer of s_J.
    """

    center_lambda: float = 2.0
    center_gain: float = 4.0
    center_layer: float = 0.1
    temperature_gain: float = 2.0
    temperature_layer: float = 0.2
    potential_lambda: float = 1.5
    potential_gain: float = 60.0
    potential_layer: float = 5.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(
                self, f.name, _nonneg_scalar(f.name, getattr(self, f.name), positive=True)
            )
