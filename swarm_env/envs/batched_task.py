"""The task's time signals for N swarms at once: reference, disturbance and force bound.

:class:`BatchedTask` reads a :class:`~swarm_env.envs.spec.TaskSpec` built by
:mod:`swarm_env.envs.tasks` and evaluates, for a vector of times ``t`` (N,), the
reference (the center and its derivatives by
:meth:`~swarm_env.core.references.Circle.at_angle`, the circle's own formula), the
disturbance and the bound with the same formulas as
:class:`~swarm_env.core.simulation.SinusoidalDisturbance` and
:class:`~swarm_env.core.simulation.BoundSchedule`. A disturbance of another type is
evaluated swarm by swarm through its own ``__call__``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm_env.core.references import Circle
from swarm_env.core.simulation import BoundSchedule, SinusoidalDisturbance
from swarm_env.envs.spec import TaskSpec
from swarm_env.envs.tasks import CircleReference, RegulationReference
from swarm_env.errors import InvalidValueError

__all__ = ["BatchedReference", "BatchedTask"]


@dataclass(frozen=True)
class BatchedReference:
    """:class:`~swarm_env.core.references.ReferenceSample` of N swarms (fields batched).

    The tasks' temperature and potential references are constant (their targets), so
    their derivatives are zero.
    """

    center: np.ndarray  # (N, n), m
    center_rate: np.ndarray  # (N, n), m/s
    center_accel: np.ndarray  # (N, n), m/s^2
    temperature: np.ndarray  # (N,), T_des
    potential: np.ndarray  # (N,), J_des
    temperature_rate: float = 0.0
    potential_rate: float = 0.0
    potential_accel: float = 0.0


class BatchedTask:
    """Vectorised reference, disturbance and bound of one task.

    Raises
    ------
    InvalidValueError
        For a task whose reference is not one of :mod:`swarm_env.envs.tasks`' kinds.
    """

    def __init__(self, task: TaskSpec) -> None:
        self.task = task
        self.num_members, self.dim = task.params.num_members, task.params.dim
        maker = task.make_reference
        self.circle: Circle | None
        if isinstance(maker, CircleReference):
            self.circle = maker.circle
        elif isinstance(maker, RegulationReference):
            self.circle = None
        else:
            raise InvalidValueError(
                f"the batched env supports the circle and regulation tasks of "
                f"swarm_env.envs.tasks, got a reference maker {type(maker).__name__}"
            )
        self._bounds: BoundSchedule | None = task.bounds

    def reference(self, t: np.ndarray, targets: np.ndarray) -> BatchedReference:
        """The reference at ``t`` (N,) with the episodes' ``targets`` (N, 2): T_des, J_des."""
        c = self.circle
        if c is not None:
            ang = c.angle(t)
            pos, vel, acc = c.at_angle(np.cos(ang), np.sin(ang))
        else:
            size = (t.shape[0], self.dim)
            pos, vel, acc = np.zeros(size), np.zeros(size), np.zeros(size)
        return BatchedReference(pos, vel, acc, targets[:, 0], targets[:, 1])

    def disturbance(self, t: np.ndarray) -> np.ndarray | None:
        """d(t) as (N, 1, n) (the same on every member) or (N, M, n); None without one."""
        dist = self.task.disturbance
        if dist is None:
            return None
        if isinstance(dist, SinusoidalDisturbance):
            return dist.vectors(np.sin(dist.angle(t)))[:, None, :]
        return np.stack([dist(float(ti), self.num_members) for ti in t])

    def bound(self, t: np.ndarray) -> np.ndarray | None:
        """U(t), (N,) N; None when the allocation is unbounded."""
        b = self._bounds
        if b is None:
            return None
        return np.where(t < b.switch_time, b.transient, b.steady)
