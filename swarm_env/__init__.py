"""Energetic swarm control (sliding modes + control allocation) as a robot simulator.

The layers are subpackages that import downwards only: ``allocation`` and ``core`` are
numpy and scipy alone, ``output`` draws with PIL and matplotlib, ``robots.world`` is the
only module that talks to the physics engine (PyBullet), and ``scenarios``, ``envs``,
``studies``, ``rl`` and ``cli`` build on them. Importing this package registers the
Gymnasium environments and loads no physics engine.
"""

from swarm_env import envs as _envs  # noqa: F401  (registers the Gymnasium environments)
from swarm_env.core.model import CoincidentMembersError, SwarmEvaluation, SwarmModel, SwarmOutputs
from swarm_env.core.params import ControllerGains, SwarmParams
from swarm_env.core.references import Circle, Constant, FromCallable, Reference, Sinusoid
from swarm_env.core.sliding import ControlOutput, SlidingController
from swarm_env.envs.expert import ExpertPolicy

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
