"""The two tasks of the environments, built from the scenarios' own configurations.

``circle``
    :class:`~swarm_env.scenarios.wmr_circle.WmrConfig` (the ``wmr-circle`` run): center on
    ``(5 cos t, 5 sin t)`` (first two axes), ``2 sin t`` N along x on every member,
    QP allocation bounded by 25 N before 5 s and 17 N after, T_des = 1, J_des = 30
    for six members.
``regulation``
    :class:`~swarm_env.scenarios.regulation.RegulationConfig` (the paper's first run): 20 members,
    center held at the origin, T_des = 1, J_des = 200, unbounded pinv allocation, no
    disturbance.

Other member counts pose the same task per member
(:class:`~swarm_env.scenarios.scaling.MemberScale`): the room per member, each member's
total interaction and the energy per member are kept, so J_des, the start ball, the arena
and the J channel of the action grow with M; both envs and ``run``/``seeds`` use the
same definition.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_env.core.placement import initial_state, required_radius
from swarm_env.core.references import Circle, Constant, Reference
from swarm_env.envs.spec import TaskSpec
from swarm_env.errors import InvalidValueError
from swarm_env.scenarios.regulation import RegulationConfig
from swarm_env.scenarios.scaling import MemberScale
from swarm_env.scenarios.wmr_circle import BASE_MEMBERS, BASE_POTENTIAL, WmrConfig

__all__ = [
    "TASKS",
    "CIRCLE_ACTION_SCALE",
    "REGULATION_ACTION_SCALE",
    "BallStart",
    "CircleReference",
    "RegulationReference",
    "circle_task",
    "regulation_task",
]

TASKS = ("circle", "regulation")

#: A member farther than this (m) from the desired center ends an episode, at the
#: paper's member counts; it grows with the room per member.
ARENA_RADIUS = 20.0

#: Virtual input per unit action on the circle task: (center accel m/s^2 on every axis,
#: T rate 1/s, J second derivative m^2/s^2 at J_des = 30). Measured with
#: ``benchmarks.envs.expert_nu_percentiles`` over ten 30 s expert episodes (seeds
#: 0-9): largest |nu| per channel (10.97, 9.14, 8.30, 106) on ``EnergeticSwarm-v0`` and
#: (9.41, 8.13, 9.05, 70.0) on the point-mass env, rounded up, one scale for all center
#: axes. The 99.5th percentile, (9.32, 6.76, 4.78, 86.3), was tried first: clipping the
#: rare peaks (a close pass 25 s into seed 1 asks nu_T = 7 and nu_J = 130) let T overshoot
#: to 2.5 and raised the expert's steady T error from 0.18 to 1.5 in virtual mode.
CIRCLE_ACTION_SCALE = (12.0, 10.0, 120.0)
#: The same for the regulation task at M = 20, J_des = 200 (point-mass env, seeds 0-9):
#: largest |nu| (4.50, 4.63, 16.0, 911), rounded up.
REGULATION_ACTION_SCALE = (5.0, 16.0, 1000.0)


@dataclass(frozen=True)
class CircleReference:
    """``(T_des, J_des) -> Reference``: the center on ``circle``, constant T_des and J_des.

    A module-level frozen dataclass (not a closure), so a task and the env holding it
    pickle.
    """

    circle: Circle

    def __call__(self, temperature: float, potential: float) -> Reference:
        return Reference(self.circle, Constant(float(temperature)), Constant(float(potential)))


@dataclass(frozen=True)
class RegulationReference:
    """``(T_des, J_des) -> Reference``: the center held at the origin of ``dim`` axes."""

    dim: int

    def __call__(self, temperature: float, potential: float) -> Reference:
        return Reference.regulation(float(temperature), float(potential), self.dim)


@dataclass(frozen=True)
class BallStart:
    """``rng -> (x, v)``: :func:`initial_state` in a ball around the path's start.

    Attributes
    ----------
    num_members, dim : int
    radius, min_distance : float, m
    path : Circle or None
        The ball is centred on ``path(0)`` and the velocities spread around its rate;
        None: the origin, at rest.
    """

    num_members: int
    dim: int
    radius: float
    min_distance: float = 0.5
    path: Circle | None = None

    def __call__(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        if self.path is None:
            return initial_state(
                self.num_members, self.dim, rng, radius=self.radius,
                min_distance=self.min_distance,
            )  # fmt: skip
        pos, vel, _ = self.path(0.0)
        return initial_state(
            self.num_members, self.dim, rng, radius=self.radius,
            min_distance=self.min_distance, center=pos, velocity=vel,
        )  # fmt: skip


def _scale(values: tuple[float, float, float], dim: int, j_factor: float) -> np.ndarray:
    center, temp, pot = values
    return np.array([center] * dim + [temp, pot * j_factor])


def circle_task(config: Any = None, *, num_members: int | None = None, dim: int = 2) -> TaskSpec:
    """The ``wmr-circle`` task.

    Parameters
    ----------
    config : WmrConfig, optional
        Default ``WmrConfig()``; its seed, duration and loop fields are not used here.
    num_members : int, optional
        M >= 2 (default ``config.num_members``, 6).
    dim : int
        n >= 2; the circle lies in the first two axes.
    """
    config = WmrConfig() if config is None else config
    m = config.num_members if num_members is None else num_members
    if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim < 2:
        raise InvalidValueError(
            f"dim must be an integer >= 2 for task='circle' (a planar circle), got {dim!r}"
        )
    dim = int(dim)
    scale = MemberScale(config.num_members, m, dim)
    if m != config.num_members:
        config = config.with_members(m) if dim == 2 else config
    radius, rate = config.radius, config.angular_rate
    circle = Circle(radius, rate, dim=dim)
    direction = tuple(config.disturbance.direction) + (0.0,) * (dim - 2)
    disturbance = dataclasses.replace(config.disturbance, direction=direction[:dim])
    init: Callable[[np.random.Generator], tuple[np.ndarray, np.ndarray]]
    if dim == 2:
        params, gains, j_des = config.params, config.gains, config.potential_target
        init = config.initial_state  # exactly the wmr-circle run's draw
    else:
        params, gains = scale.params(config.params), scale.gains(config.gains)
        j_des = config.potential_target * scale.potential
        init = BallStart(m, dim, config.start_radius * scale.length, 1.0, circle)
    j_factor = j_des / BASE_POTENTIAL
    angles = np.linspace(0.0, 2.0 * math.pi, 121)
    path = np.stack((radius * np.cos(angles), radius * np.sin(angles)), axis=1)
    length = math.sqrt(2.0 * j_des / float(params.potential_weights.sum()))
    return TaskSpec(
        name="circle",
        params=params,
        gains=gains,
        make_reference=CircleReference(circle),
        initial_state=init,
        disturbance=disturbance,
        bounds=config.bounds,
        temperature_target=config.temperature_target,
        potential_target=j_des,
        action_scale=_scale(CIRCLE_ACTION_SCALE, dim, j_factor),
        phase_rate=rate,
        path=path,
        view_radius=radius + max(4.5, 1.5 * length),
        arena_radius=ARENA_RADIUS * MemberScale(BASE_MEMBERS, m, dim).length,
    )


def regulation_task(
    config: RegulationConfig | None = None, *, num_members: int | None = None, dim: int = 2
) -> TaskSpec:
    """The paper's regulation task (``config`` defaults to ``RegulationConfig()``).

    Parameters
    ----------
    config : RegulationConfig, optional
        Its ``dt`` and ``duration`` are not used (the env runs at 60 Hz).
    num_members : int, optional
        M >= 2 (default ``config.num_members``, 20).
    dim : int
        n >= 1.
    """
    config = RegulationConfig() if config is None else config
    m0 = config.num_members
    m = m0 if num_members is None else num_members
    if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim < 1:
        raise InvalidValueError(f"dim must be an integer >= 1, got {dim!r}")
    dim = int(dim)
    scale = MemberScale(m0, m, dim)
    params, gains = scale.params(config.params), scale.gains(config.gains)
    j_des = config.potential_target * scale.potential
    # run_regulation's draw at M = 20: a 3 m ball, 0.5 m apart, N(0, 1) velocities
    spread = max(3.0 * scale.length, required_radius(m, dim, 0.5))
    init = BallStart(m, dim, spread)

    length = math.sqrt(2.0 * j_des / float(params.potential_weights.sum()))
    return TaskSpec(
        name="regulation",
        params=params,
        gains=gains,
        make_reference=RegulationReference(dim),
        initial_state=init,
        disturbance=None,
        bounds=None,
        temperature_target=config.temperature_target,
        potential_target=j_des,
        action_scale=_scale(REGULATION_ACTION_SCALE, dim, scale.potential),
        phase_rate=1.0,
        path=None,
        view_radius=3.0 * length,
        arena_radius=ARENA_RADIUS * MemberScale(m0, m, 2).length,
    )
