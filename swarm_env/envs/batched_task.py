"""The task's time signals for N swarms at once: reference, disturbance and force bound.

:class:`BatchedTask` reads a :class:`~swarm_env.envs.spec.TaskSpec` built by
:mod:`swarm_env.envs.tasks` and evaluates, for a vector of times ``t`` (N,), the
reference center with its derivatives, the disturbance and the bound with the same
formulas as :class:`~swarm_env.core.references.Circle`,
:class:`~swarm_env.core.simulation.SinusoidalDisturbance` and
:class:`~swarm_env.core.simulation.BoundSchedule`. A disturbance of another type is
evaluated swarm by swarm through its own ``__call__``.
"""

from __future__ import annotations

import numpy as np

from swarm_env.core.references import Circle
from swarm_env.core.simulation import BoundSchedule, SinusoidalDisturbance
from swarm_env.envs.spec import TaskSpec
from swarm_env.envs.tasks import CircleReference, RegulationReference
from swarm_env.errors import InvalidValueError

__all__ = ["BatchedTask"]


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
        dist = task.disturbance
        self._sine: tuple[float, float, float, np.ndarray] | None = None
        if isinstance(dist, SinusoidalDisturbance):
            d = np.asarray(dist.direction, dtype=float)
            unit = d / float(np.linalg.norm(d))
            self._sine = (dist.amplitude, dist.angular_rate, dist.phase, unit)
        self._bounds: BoundSchedule | None = task.bounds

    def reference(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired center, its rate and acceleration at ``t``, each (N, n)."""
        size = (t.shape[0], self.dim)
        pos, vel, acc = np.zeros(size), np.zeros(size), np.zeros(size)
        c = self.circle
        if c is not None:
            w, r = c.angular_rate, c.radius
            ang = w * t + c.phase
            cos, sin = np.cos(ang), np.sin(ang)
            pos[:, 0] = c.center[0] + r * cos
            pos[:, 1] = c.center[1] + r * sin
            vel[:, 0] = -r * w * sin
            vel[:, 1] = r * w * cos
            acc[:, 0] = -r * w * w * cos
            acc[:, 1] = -r * w * w * sin
        return pos, vel, acc

    def disturbance(self, t: np.ndarray) -> np.ndarray | None:
        """d(t) as (N, 1, n) (the same on every member) or (N, M, n); None without one."""
        dist = self.task.disturbance
        if dist is None:
            return None
        if self._sine is not None:
            amp, rate, phase, unit = self._sine
            mag = amp * np.sin(rate * t + phase)
            return (mag[:, None] * unit)[:, None, :]
        return np.stack([dist(float(ti), self.num_members) for ti in t])

    def bound(self, t: np.ndarray) -> np.ndarray | None:
        """U(t), (N,) N; None when the allocation is unbounded."""
        b = self._bounds
        if b is None:
            return None
        return np.where(t < b.switch_time, b.transient, b.steady)
