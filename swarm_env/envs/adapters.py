"""Two small adapters that let an env drive the existing simulation without changing it.

* :class:`ActionController` stands in for the :class:`SlidingController` inside the
  :class:`SwarmSimulation`: it evaluates the sliding laws at the state the simulation
  is at and returns either the agent's ``nu`` (virtual mode) or the laws' ``nu`` plus
  the agent's residual (residual mode). A zero residual adds ``0.0``, so residual mode
  with zero action is the scenario's own closed loop, bit for bit.
* :class:`CachingSwarmModel` remembers its last :meth:`evaluate`. The env evaluates the
  model at the post-step state for the observation; the next control step evaluates at
  the very same state and gets the cached result, so a step costs one model evaluation,
  as in the bare simulation loop. :class:`CachingReference` does the same for the
  reference.
"""

from __future__ import annotations

import numpy as np

from swarm_env.core.model import SwarmEvaluation, SwarmModel
from swarm_env.core.params import ControllerGains, SwarmParams
from swarm_env.core.references import Reference, ReferenceSample
from swarm_env.core.sliding import ControlOutput, SlidingController

__all__ = ["ActionController", "CachingReference", "CachingSwarmModel"]


class CachingSwarmModel(SwarmModel):
    """A :class:`SwarmModel` whose :meth:`evaluate` reuses its last result for the same state.

    The cache holds one entry keyed by the values (not the identity) of ``x`` and ``v``:
    :meth:`evaluate` is a pure function of them, so a hit returns exactly what a fresh
    call would (the same object, which callers only read).
    """

    def __init__(self, params: SwarmParams) -> None:
        super().__init__(params)
        self._key_x: np.ndarray | None = None
        self._key_v: np.ndarray | None = None
        self._cached: SwarmEvaluation | None = None

    def evaluate(self, x: np.ndarray, v: np.ndarray) -> SwarmEvaluation:
        """Outputs, interaction, drift and B at ``(x, v)`` (cached; see the class doc)."""
        kx, kv = self._key_x, self._key_v
        if (
            kx is not None
            and kv is not None
            and x.shape == kx.shape
            and v.shape == kv.shape
            and (x == kx).all()
            and (v == kv).all()
            and self._cached is not None
        ):
            return self._cached
        ev = super().evaluate(x, v)
        self._key_x = np.array(x, dtype=float)
        self._key_v = np.array(v, dtype=float)
        self._cached = ev
        return ev


class CachingReference:
    """A :class:`Reference` whose :meth:`sample` reuses its last result for the same time.

    The env samples the reference at the post-step time for the observation; the next
    control step samples at the same time and gets the same (read-only) sample.
    """

    def __init__(self, reference: Reference) -> None:
        self.reference = reference
        self.center = reference.center
        self.temperature = reference.temperature
        self.potential = reference.potential
        self._t: float | None = None
        self._sample: ReferenceSample | None = None

    def sample(self, t: float) -> ReferenceSample:
        """The reference at ``t`` (s), cached."""
        if t != self._t or self._sample is None:
            self._sample = self.reference.sample(t)
            self._t = t
        return self._sample


class ActionController:
    """Drop-in for the simulation's controller that applies the agent's action.

    Parameters
    ----------
    gains : ControllerGains
        Gains of the wrapped :class:`SlidingController` (the scenario's).
    mode : {"virtual", "residual"}
        ``"virtual"``: the returned ``nu`` is :attr:`command`. ``"residual"``: it is the
        sliding laws' ``nu`` plus :attr:`command`.
    size : int
        Length of nu, n + 2.

    Attributes
    ----------
    base : SlidingController
    command : (n + 2,) array
        Set by the env before each control step.
    """

    def __init__(self, gains: ControllerGains, mode: str, size: int) -> None:
        self.base = SlidingController(gains)
        self.gains = gains
        self.mode = mode
        self.command = np.zeros(size)

    def compute(self, ev: SwarmEvaluation, ref: ReferenceSample) -> ControlOutput:
        """The sliding laws at ``ev``, with ``nu`` replaced or offset by :attr:`command`."""
        out = self.base.compute(ev, ref)
        # out.nu is a fresh array of this call: edit it in place (x + 0.0 == x exactly)
        if self.mode == "virtual":
            out.nu[:] = self.command
        else:
            np.add(out.nu, self.command, out=out.nu)
        return out
