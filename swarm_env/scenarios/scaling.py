"""One definition of a task at any member count: what ``--members M`` means.

A task is written for ``M0`` members (six for ``wmr-circle``, 20 for ``regulation``).
At ``M`` members it is *the same task per member*: every member keeps the room, the
forces and the energy it had at ``M0``.

* **Room.** Each member keeps its share of the area (volume in n-D): lengths scale with
  ``L = (M / M0)^(1/n)``: the start ball's radius, the potential's target through
  ``J = 1/2 sum |x_i - xbar|^2``, which grows as ``M L^2`` (``J_des = J0 (M / M0)^2`` in
  the plane), and the arena an episode must stay in.
* **Forces.** The interaction (3)-(4) sums over every other member, and its attraction
  ``B / r`` never decays, so with fixed ``A`` and ``B`` a member of a large swarm feels
  ``B (M - 1)`` newtons of pull: at M = 50 it is 98 N against a 17 N actuator bound,
  and the swarm collapses. The pair law is normalised by the number of partners
  (mean-field scaling, ``B_M = B0 (M0 - 1) / (M - 1)``), so each member's total pull is
  the same, and the pair equilibrium distance ``A / B`` grows with ``L`` so that the
  free swarm's radius keeps pace with the start ball and the target (with a ``1 / r``
  repulsion the free swarm's radius is about ``A / B`` whatever M is).
* **Energy.** The temperature is per member (5) and is kept; the actuator bounds, the
  disturbance and the safety distance are per member and are kept; the potential's
  sliding gain and boundary layer scale with ``J_des`` (the law's terms are all in units
  of J), so its reaching time is kept.

At ``M = M0`` every factor is exactly 1 and the task is the paper's.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from swarm_env.core.params import ControllerGains, SwarmParams
from swarm_env.validation import positive_int

__all__ = ["MemberScale"]


@dataclass(frozen=True)
class MemberScale:
    """The factors that pose a task written for ``base_members`` at ``num_members``.

    Parameters
    ----------
    base_members : int
        ``M0``, the member count the task was written for (>= 2).
    num_members : int
        ``M`` (>= 2).
    dim : int
        ``n``, the space's dimension (>= 1).
    """

    base_members: int
    num_members: int
    dim: int = 2

    def __post_init__(self) -> None:
        object.__setattr__(self, "base_members", positive_int("base_members", self.base_members, 2))
        object.__setattr__(self, "num_members", positive_int("num_members", self.num_members, 2))
        object.__setattr__(self, "dim", positive_int("dim", self.dim, 1))

    @property
    def identity(self) -> bool:
        """True at ``M = M0``: every factor is 1."""
        return self.num_members == self.base_members

    @property
    def length(self) -> float:
        """``L = (M / M0)^(1/n)``: the factor of every length (start radius, arena)."""
        if self.identity:
            return 1.0
        return (self.num_members / self.base_members) ** (1.0 / self.dim)

    @property
    def potential(self) -> float:
        """``(M / M0) L^2``: the factor of ``J_des`` (and of J's gains and action scale)."""
        if self.identity:
            return 1.0
        return self.num_members / self.base_members * self.length**2

    @property
    def partners(self) -> float:
        """``(M0 - 1) / (M - 1)``: the factor of each pair's interaction strength."""
        return (self.base_members - 1) / (self.num_members - 1)

    def params(self, base: SwarmParams) -> SwarmParams:
        """``base`` (written for ``M0`` members; uniform per-member fields) at ``M``.

        Raises
        ------
        InvalidValueError
            If a per-member field of ``base`` differs between members.
        """
        params = base.with_members(self.num_members)
        if params.dim != self.dim:
            params = dataclasses.replace(params, dim=self.dim)
        if self.identity:
            return params
        return dataclasses.replace(
            params,
            attraction=base.attraction * self.partners,
            repulsion=base.repulsion * self.partners * self.length,
        )

    def gains(self, base: ControllerGains) -> ControllerGains:
        """``base`` with the potential's gain and boundary layer scaled with ``J_des``."""
        if self.identity:
            return base
        return dataclasses.replace(
            base,
            potential_gain=base.potential_gain * self.potential,
            potential_layer=base.potential_layer * self.potential,
        )
