"""Energetic swarm control (sliding modes + control allocation) as a robot simulator.

The pure-numpy layers (``params``, ``swarm``, ``references``, ``control``,
``allocation``, ``tracking``) import no PyBullet; ``robots`` is the only module
that talks to the physics engine.
"""

from . import envs as _envs  # noqa: F401  (registers the Gymnasium environments)
from .control import ControlOutput, SlidingController
from .expert import ExpertPolicy
from .params import ControllerGains, SwarmParams
from .references import Circle, Constant, FromCallable, Reference, Sinusoid
from .swarm import CoincidentMembersError, SwarmEvaluation, SwarmModel, SwarmOutputs

__all__ = [
    "Circle",
    "CoincidentMembersError",
    "Constant",
    "ControlOutput",
    "ControllerGains",
    "ExpertPolicy",
    "FromCallable",
    "Reference",
    "Sinusoid",
    "SlidingController",
    "SwarmEvaluation",
    "SwarmModel",
    "SwarmOutputs",
    "SwarmParams",
]

__version__ = "0.1.0"
