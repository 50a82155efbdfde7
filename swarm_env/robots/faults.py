"""Faults of real robots, as options: sensor noise, actuation delay, slip, mass spread, failure.

:class:`FaultConfig` states what may go wrong in a run; at every reset the two-loop scheme
draws one episode's faults from it (:meth:`FaultConfig.draw`, an :class:`EpisodeFaults`)
with its own random stream (:func:`fault_rng`), apart from the stream of the start
placement, so turning a fault on changes nothing else. With every option off
(``FaultConfig()``) nothing is drawn and the scheme runs exactly as without faults.

The fault models (``docs/robustness.md``):

* **Sensor noise** ``sensor_noise = sigma``: every measurement of a robot (at every
  tracker step, before the tracker and the swarm model see it) has independent Gaussian
  noise of standard deviation ``sigma`` m on each axis of its position and ``sigma`` m/s
  on each axis of its velocity; the heading and the yaw rate are exact. Collisions,
  tracking errors and the reported outputs are measured on the true state.
* **Actuation delay** ``actuation_delay = K``: the wheel speeds the tracker commands
  reach the motors ``K`` physics steps (``K / 240`` s) later (:class:`DelayLine`).
* **Friction** ``friction_range = (lo, hi)``: each robot's tyre friction is its URDF value
  times a factor drawn uniformly in ``[lo, hi]`` at reset (``lo == hi``: that factor for
  every robot).
* **Mass** ``mass_range = (lo, hi)``: each robot's links (mass and inertia) are scaled by
  a factor drawn the same way; the motors' torque stays.
* **Failure** ``failures = ((i, t), ...)``: robot ``i`` stops dead at the first control
  tick at or after ``t`` s (its velocity set to zero, as by a brake that holds within one
  physics step), its motors are switched off and it stays where it stopped as a fixed
  obstacle; the swarm goes on with the other robots.
* **Domain randomisation** ``randomize=True``: :data:`RANDOMIZE` drawn per episode: sigma
  uniform in ``[0, 0.02]`` m, ``K`` uniform in ``{0, 1, 2}``, friction factors per robot
  uniform in ``[0.7, 1.3]`` and mass factors in ``[0.8, 1.2]``. A component given
  explicitly keeps its given value. A failure changes the number of members during the
  episode, so it is not part of the preset: combine ``failures`` with it.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from swarm_env.errors import InvalidValueError
from swarm_env.robots.state import RobotState
from swarm_env.validation import integer, number, positive_float

__all__ = [
    "FAULT_STREAM",
    "NOISE_MARGIN",
    "RANDOMIZE",
    "DelayLine",
    "EpisodeFaults",
    "FaultConfig",
    "fault_rng",
    "noise_margin",
    "as_failures",
    "parse_failure",
]

#: Spawn key of the faults' random stream (apart from the start placement's).
FAULT_STREAM = 0xFA17
#: Barrier distance added per metre of sensor noise: 3 sqrt(2), three standard deviations
#: of the noise on a pair's measured separation (two independent positions), so the
#: barrier's ``D`` keeps the true pair apart while the measured one is within 3 sigma.
NOISE_MARGIN = 3.0 * math.sqrt(2.0)
#: Largest actuation delay accepted, physics steps (one second at 240 Hz).
MAX_DELAY = 240


def noise_margin(sigma: float) -> float:
    """Barrier distance (m) added for sensor noise of ``sigma`` m: ``NOISE_MARGIN sigma``."""
    return NOISE_MARGIN * float(sigma)


def _factor_range(name: str, value: Any) -> tuple[float, float] | None:
    """``None``, or ``value`` as ``(lo, hi)`` with ``0 < lo <= hi`` (finite)."""
    if value is None:
        return None
    if isinstance(value, str):
        value = value.split(",")
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise InvalidValueError(f"{name} must be a pair LO,HI of factors, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo <= hi):
        raise InvalidValueError(
            f"{name} must satisfy 0 < LO <= HI (finite factors), got LO={lo:g}, HI={hi:g}"
        )
    return lo, hi


def parse_failure(value: Any) -> tuple[int, float]:
    """One failure from ``"I@T"`` or a pair ``(I, T)``: robot index and time (s).

    Raises
    ------
    InvalidValueError
        For anything else, a negative index or a time that is not a finite number > 0.
    """
    if isinstance(value, str):
        index, sep, time = value.partition("@")
        if not sep:
            raise InvalidValueError(
                f"a failure must look like I@T (robot index @ time in s, e.g. 2@10), got {value!r}"
            )
        try:
            pair: tuple[Any, Any] = (int(index), float(time))
        except ValueError:
            raise InvalidValueError(
                f"a failure must look like I@T (robot index @ time in s, e.g. 2@10), got {value!r}"
            ) from None
    else:
        try:
            pair = tuple(value)  # type: ignore[assignment]
        except TypeError:
            pair = ()  # type: ignore[assignment]
        if len(pair) != 2:
            raise InvalidValueError(f"a failure must be 'I@T' or a pair (I, T), got {value!r}")
    index = integer("failure robot index", pair[0], 0)
    time = number("failure time", pair[1], 0.0, lo_open=True)
    return index, time


def as_failures(values: Iterable[Any] | str | None) -> tuple[tuple[int, float], ...]:
    """Failures from the settings' forms: None, ``"I@T"``, a pair or a list of either."""
    if values is None:
        return ()
    if isinstance(values, str):
        return (parse_failure(values),)
    items = list(values)
    if len(items) == 2 and not isinstance(items[0], (str, list, tuple)):
        return (parse_failure(items),)
    return tuple(parse_failure(v) for v in items)


@dataclass(frozen=True)
class FaultConfig:
    """What may go wrong in a run (module docstring); the default is no fault at all.

    Parameters
    ----------
    sensor_noise : float
        ``sigma`` >= 0: m on measured positions, m/s on measured velocities.
    actuation_delay : int
        ``K`` >= 0 physics steps between a wheel command and the motors (at most 240).
    friction_range, mass_range : (lo, hi) or None
        Factors ``0 < lo <= hi`` drawn per robot at reset; also ``"LO,HI"``.
    failures : tuple of (int, float)
        ``(robot index, time s)`` pairs, or ``"I@T"`` strings; one per robot at most.
    randomize : bool
        Draw :data:`RANDOMIZE` per episode for the components not given.
    seed : int or None
        Selects another fault stream for the same run seed (:func:`fault_rng`); None
        (the default): the stream of the run's seed alone.

    Raises
    ------
    InvalidValueError
        For a negative or non-finite sigma, a delay that is not an integer in [0, 240], a
        range with ``lo > hi`` or a non-positive factor, a malformed failure or a robot that
        fails twice. The robot indices and the failure times are checked against the run
        (:meth:`check_run`).
    """

    sensor_noise: float = 0.0
    actuation_delay: int = 0
    friction_range: tuple[float, float] | None = None
    mass_range: tuple[float, float] | None = None
    failures: tuple[tuple[int, float], ...] = field(default=())
    randomize: bool = False
    seed: int | None = None

    def __post_init__(self) -> None:
        setf = object.__setattr__
        sigma = positive_float("sensor_noise", self.sensor_noise, allow_zero=True)
        setf(self, "sensor_noise", sigma)
        delay = integer("actuation_delay", self.actuation_delay, 0, MAX_DELAY)
        setf(self, "actuation_delay", delay)
        setf(self, "friction_range", _factor_range("friction_range", self.friction_range))
        setf(self, "mass_range", _factor_range("mass_range", self.mass_range))
        parsed = tuple(sorted(as_failures(self.failures), key=lambda f: (f[1], f[0])))
        robots = [i for i, _ in parsed]
        if len(set(robots)) != len(robots):
            raise InvalidValueError(f"a robot can fail once only, got failures {list(parsed)}")
        setf(self, "failures", parsed)
        if not isinstance(self.randomize, (bool, np.bool_)):
            raise InvalidValueError(f"randomize must be True or False, got {self.randomize!r}")
        setf(self, "randomize", bool(self.randomize))
        if self.seed is not None:
            setf(self, "seed", integer("fault seed", self.seed, 0))

    @property
    def active(self) -> bool:
        """Whether any fault is on (else the scheme runs exactly as without faults)."""
        return bool(
            self.sensor_noise > 0
            or self.actuation_delay > 0
            or self.friction_range
            or self.mass_range
            or self.failures
            or self.randomize
        )

    def check_run(self, num_robots: int, duration: float | None) -> None:
        """Refuse failures of robots the run does not have, at times outside it, or so many
        that fewer than two robots would remain.

        Raises
        ------
        InvalidValueError
        """
        for index, time in self.failures:
            if index >= num_robots:
                raise InvalidValueError(
                    f"failure {index}@{time:g}: robot index {index} out of range; the run has "
                    f"{num_robots} robots (allowed: 0 to {num_robots - 1})"
                )
            if duration is not None and time >= duration:
                raise InvalidValueError(
                    f"failure {index}@{time:g}: time {time:g} s is outside the episode "
                    f"(allowed: 0 < T < duration = {duration:g} s)"
                )
        if num_robots - len(self.failures) < 2:
            raise InvalidValueError(
                f"{len(self.failures)} failures leave fewer than 2 of {num_robots} robots "
                "running: a swarm needs two members"
            )

    def draw(self, num_robots: int, rng: np.random.Generator) -> EpisodeFaults:
        """One episode's faults; the sub-streams are spawned from ``rng`` (one per
        component), so each component's draw does not depend on which others are on."""
        levels, friction_rng, mass_rng, noise_rng = rng.spawn(4)
        preset = RANDOMIZE if self.randomize else None
        sigma, delay = self.sensor_noise, self.actuation_delay
        friction, mass = self.friction_range, self.mass_range
        if preset is not None:
            # one draw of each level whatever was given, so the streams stay aligned
            drawn_sigma = float(levels.uniform(0.0, preset.sensor_noise))
            drawn_delay = int(levels.integers(0, preset.actuation_delay + 1))
            sigma = sigma if sigma > 0 else drawn_sigma
            delay = delay if delay > 0 else drawn_delay
            friction = friction or preset.friction_range
            mass = mass or preset.mass_range
        return EpisodeFaults(
            sensor_noise=sigma,
            actuation_delay=delay,
            friction=_factors(friction, num_robots, friction_rng),
            mass=_factors(mass, num_robots, mass_rng),
            failures=self.failures,
            noise_rng=noise_rng,
        )

    def with_options(self, **options: Any) -> FaultConfig:
        """This config with the given fields replaced (None values ignored)."""
        given = {k: v for k, v in options.items() if v is not None}
        return replace(self, **given) if given else self


def _factors(
    span: tuple[float, float] | None, n: int, rng: np.random.Generator
) -> np.ndarray | None:
    """Per-robot factors uniform in ``span``, or None where every factor would be 1."""
    if span is None:
        return None
    lo, hi = span
    factors = np.full(n, lo) if lo == hi else rng.uniform(lo, hi, n)
    return None if np.all(factors == 1.0) else factors


#: The domain-randomisation preset: upper ends of sigma (m) and K (steps), and the ranges
#: of the per-robot friction and mass factors (module docstring).
RANDOMIZE = FaultConfig(
    sensor_noise=0.02, actuation_delay=2, friction_range=(0.7, 1.3), mass_range=(0.8, 1.2)
)


def fault_rng(run_seed: int | None, fault_seed: int | None = None) -> np.random.Generator:
    """The faults' random stream, apart from the stream that places the start: seeded by
    ``run_seed`` and ``fault_seed`` together (either may be None; both None: fresh
    entropy) under its own spawn key."""
    given = [s for s in (fault_seed, run_seed) if s is not None]
    entropy = given if len(given) > 1 else (given[0] if given else None)
    return np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=(FAULT_STREAM,)))


@dataclass
class EpisodeFaults:
    """One episode's faults, as drawn (:meth:`FaultConfig.draw`).

    Attributes
    ----------
    sensor_noise : float, m and m/s
    actuation_delay : int, physics steps
    friction, mass : (N,) arrays or None
        Per-robot factors (None: all 1).
    failures : tuple of (int, float)
        ``(robot, time)``, in time order.
    noise_rng : numpy.random.Generator
        The measurement noise's stream.
    """

    sensor_noise: float
    actuation_delay: int
    friction: np.ndarray | None
    mass: np.ndarray | None
    failures: tuple[tuple[int, float], ...]
    noise_rng: np.random.Generator

    def measure(self, state: RobotState) -> RobotState:
        """``state`` as the sensors report it: position and velocity with noise (a new
        state), or ``state`` itself without noise."""
        sigma = self.sensor_noise
        if sigma <= 0.0:
            return state
        noise = self.noise_rng.normal(0.0, sigma, (len(state.heading), 4))
        return RobotState(
            state.position + noise[:, :2], state.heading, state.velocity + noise[:, 2:],
            state.yaw_rate,
        )  # fmt: skip

    def summary(self) -> dict[str, Any]:
        """The drawn values, for a run's metrics."""
        return {
            "sensor_noise": self.sensor_noise,
            "actuation_delay": self.actuation_delay,
            "friction": None if self.friction is None else self.friction.tolist(),
            "mass": None if self.mass is None else self.mass.tolist(),
            "failures": [list(f) for f in self.failures],
        }


class DelayLine:
    """Wheel commands delivered ``delay`` physics steps after they were given.

    Parameters
    ----------
    delay : int
        ``K`` >= 1.
    left, right : (N,) arrays, rad/s
        What the motors run at before the first command arrives (the reset's wheel speeds).
    """

    def __init__(self, delay: int, left: np.ndarray, right: np.ndarray) -> None:
        self.delay = integer("delay", delay, 1)
        self._queue: deque[tuple[np.ndarray, np.ndarray]] = deque(
            [(left.copy(), right.copy())] * self.delay
        )

    def push(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Give the command of this physics step; returns the one due now (``K`` steps old)."""
        self._queue.append((left, right))
        return self._queue.popleft()
