"""The paper's first run as data: its configuration and the closed loop it builds.

``regulation`` is the first simulation (Fig. 2): 20 members in 2-D, the center
held at the origin, T and J regulated to 1.00 and 200.00 with the unconstrained
pseudo-inverse allocation (32). ``wmr-circle`` (the six-robot run) lives in
:mod:`swarm_env.scenarios.wmr_circle`; the runs that write files are in
:mod:`swarm_env.studies`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarm_env.core.model import SwarmModel
from swarm_env.core.params import ControllerGains, SwarmParams
from swarm_env.core.references import Reference
from swarm_env.core.simulation import SwarmSimulation, initial_state
from swarm_env.core.sliding import SlidingController
from swarm_env.errors import InvalidValueError
from swarm_env.validation import positive_float, positive_int

__all__ = ["RegulationConfig", "build_regulation"]


@dataclass(frozen=True)
class RegulationConfig:
    """The regulation run (Fig. 2).

    Parameters
    ----------
    num_members : int
        M (paper: 20).
    duration : float
        Simulated seconds.
    dt : float
        Control and integration period, s.
    temperature_target, potential_target : float
        T_des, J_des (paper: 1.00 and 200.00).
    seed : int
        Seeds the initial state (positions in a 3 m ball, velocities N(0, 1)).
    params : SwarmParams
        Swarm parameters; ``num_members`` is taken from this config.
    gains : ControllerGains
    """

    num_members: int = 20
    duration: float = 20.0
    dt: float = 0.01
    temperature_target: float = 1.0
    potential_target: float = 200.0
    seed: int = 0
    params: SwarmParams = field(default_factory=lambda: SwarmParams(num_members=20))
    gains: ControllerGains = field(default_factory=ControllerGains)

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration", positive_float("duration", self.duration))
        object.__setattr__(self, "dt", positive_float("dt", self.dt))
        if self.duration < self.dt * (1 - 1e-9):
            raise InvalidValueError(
                f"duration={self.duration:g} s is shorter than one step (dt={self.dt:g} s): "
                f"give a duration of at least {self.dt:g} s"
            )
        object.__setattr__(self, "num_members", positive_int("num_members", self.num_members, 2))
        if self.params.num_members != self.num_members:
            object.__setattr__(self, "params", self.params.with_members(self.num_members))


def build_regulation(config: RegulationConfig) -> tuple[SwarmSimulation, Reference]:
    """The closed loop of ``config``, reset to its seeded initial state.

    Returns
    -------
    sim : SwarmSimulation
        Sliding laws + unbounded pseudo-inverse allocation at ``config.dt``.
    reference : Reference
        The constant targets (center at the origin).
    """
    rng = np.random.default_rng(config.seed)
    model = SwarmModel(config.params)
    ref = Reference.regulation(config.temperature_target, config.potential_target, model.dim)
    sim = SwarmSimulation(
        model, ref, controller=SlidingController(config.gains), dt=config.dt, allocation="pinv"
    )
    x0, v0 = initial_state(model.num_members, model.dim, rng)
    sim.reset(x0, v0)
    return sim, ref
