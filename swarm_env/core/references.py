"""Reference signals: desired center xbar_des(t), temperature T_des(t), potential J_des(t).

Each signal returns its value with the derivatives the sliding laws need:
the center its first and second derivative (20), the temperature its first (23),
the potential its first and second (27). A signal is any object with
``__call__(t) -> (value, rate, accel)``; the classes here cover constants, the
paper's circle, sinusoids and user callables.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from swarm_env.errors import InvalidTypeError
from swarm_env.validation import integer, number, positive_float

__all__ = [
    "Constant",
    "Circle",
    "Sinusoid",
    "FromCallable",
    "Handover",
    "Reference",
    "ReferenceSample",
]


def _finite(name: str, value: float) -> float:
    return number(name, value)


@dataclass(frozen=True)
class Constant:
    """A constant value (scalar or vector) with zero derivatives."""

    value: float | tuple[float, ...] = 0.0

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        val = np.asarray(self.value, dtype=float)
        zero = np.zeros_like(val)
        return val.copy(), zero, zero.copy()


@dataclass(frozen=True)
class Circle:
    """The paper's center path: ``center + radius (cos(w t + phase), sin(w t + phase))``.

    Parameters
    ----------
    radius : float, m (paper: 5)
    angular_rate : float, rad/s (paper: 1)
    center : (2,) tuple, m
    phase : float, rad
    dim : int
        Space dimension; components past the second are zero.
    """

    radius: float = 5.0
    angular_rate: float = 1.0
    center: tuple[float, float] = (0.0, 0.0)
    phase: float = 0.0
    dim: int = 2

    def __post_init__(self) -> None:
        integer("Circle dim", self.dim, 2)
        _finite("radius", self.radius)
        _finite("angular_rate", self.angular_rate)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ang = self.angle(t)
        return self.at_angle(math.cos(ang), math.sin(ang))

    def angle(self, t: float | np.ndarray) -> float | np.ndarray:
        """``w t + phase`` (rad) at ``t`` (s; a float or an array)."""
        return self.angular_rate * t + self.phase

    def at_angle(
        self, cos: float | np.ndarray, sin: float | np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, rate and acceleration where the angle has this cosine and sine.

        Floats give (dim,) arrays; (N,) arrays (one angle per swarm) give (N, dim) ones.
        """
        w, r = self.angular_rate, self.radius
        shape = np.shape(cos) + (self.dim,)
        pos, vel, acc = np.zeros(shape), np.zeros(shape), np.zeros(shape)
        pos[..., 0] = self.center[0] + r * cos
        pos[..., 1] = self.center[1] + r * sin
        vel[..., 0] = -r * w * sin
        vel[..., 1] = r * w * cos
        acc[..., 0] = -r * w * w * cos
        acc[..., 1] = -r * w * w * sin
        return pos, vel, acc


@dataclass(frozen=True)
class Sinusoid:
    """``offset + amplitude sin(angular_rate t + phase)``, a scalar signal."""

    offset: float
    amplitude: float = 0.0
    angular_rate: float = 1.0
    phase: float = 0.0

    def __call__(self, t: float) -> tuple[float, float, float]:
        ang = self.angular_rate * t + self.phase
        a, w = self.amplitude, self.angular_rate
        return (
            self.offset + a * math.sin(ang),
            a * w * math.cos(ang),
            -a * w * w * math.sin(ang),
        )


class FromCallable:
    """Wrap a user function ``f(t)``; derivatives are given or central-differenced.

    Parameters
    ----------
    f : callable, t -> value (scalar or array)
    rate, accel : callable, optional
        Exact derivatives. Missing ones use central differences with step ``h``
        (error O(h^2); the default h = 1e-3 s gives about 1e-6 relative error on
        smooth signals with unit time scale).
    h : float, s
    """

    def __init__(
        self,
        f: Callable[[float], float | np.ndarray],
        rate: Callable[[float], float | np.ndarray] | None = None,
        accel: Callable[[float], float | np.ndarray] | None = None,
        h: float = 1e-3,
    ) -> None:
        if not callable(f):
            raise InvalidTypeError(f"f must be callable, got {type(f).__name__}")
        positive_float("h", h)
        self.f, self.rate, self.accel, self.h = f, rate, accel, float(h)

    def __call__(self, t: float):
        h = self.h
        val = np.asarray(self.f(t), dtype=float)
        if self.rate is not None:
            rate = np.asarray(self.rate(t), dtype=float)
        else:
            rate = (np.asarray(self.f(t + h)) - np.asarray(self.f(t - h))) / (2 * h)
        if self.accel is not None:
            acc = np.asarray(self.accel(t), dtype=float)
        elif self.rate is not None:
            acc = (np.asarray(self.rate(t + h)) - np.asarray(self.rate(t - h))) / (2 * h)
        else:
            acc = (np.asarray(self.f(t + h)) - 2 * val + np.asarray(self.f(t - h))) / h**2
        if val.ndim == 0:
            return float(val), float(rate), float(acc)
        return val, rate, acc


@dataclass(frozen=True)
class Handover:
    """``base(t) + o(t - start)``: a signal that takes over at ``start`` from a given value
    and rate and joins ``base`` with time constant ``tau``,

        o(s) = (e0 + (e1 + e0 / tau) s) exp(-s / tau)   (s >= 0; 0 before),

    ``e0``, ``e1`` the given value and rate minus ``base``'s at ``start``: ``o`` starts
    at ``e0`` with rate ``e1`` and decays with its first two derivatives (a bumpless
    transfer: the swarm's center after a robot fails, instead of a jump the sliding law
    would correct at once with the whole swarm's grip).

    Parameters
    ----------
    base : signal ``t -> (value, rate, accel)``
    start : float, s
    value, rate : (n,) arrays: the signal's value and rate at ``start``
    tau : float, s
    """

    base: Callable
    start: float
    value: tuple[float, ...]
    rate: tuple[float, ...]
    tau: float = 1.0

    def __post_init__(self) -> None:
        positive_float("tau", self.tau)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c, dc, ddc = (np.asarray(part, dtype=float) for part in self.base(t))
        s = t - self.start
        if s < 0:
            return c, dc, ddc
        c0, dc0, _ = self.base(self.start)
        k = 1.0 / self.tau
        a = np.asarray(self.value, dtype=float) - c0
        b = np.asarray(self.rate, dtype=float) - dc0 + k * a
        decay = math.exp(-k * s)
        off = (a + b * s) * decay
        d_off = (b - k * (a + b * s)) * decay
        dd_off = (k * k * (a + b * s) - 2.0 * k * b) * decay
        return c + off, dc + d_off, ddc + dd_off


@dataclass(frozen=True)
class ReferenceSample:
    """The reference at one instant (all arrays (n,), scalars float)."""

    center: np.ndarray
    center_rate: np.ndarray
    center_accel: np.ndarray
    temperature: float
    temperature_rate: float
    potential: float
    potential_rate: float
    potential_accel: float


@dataclass(frozen=True)
class Reference:
    """Desired center, temperature and potential signals.

    Parameters
    ----------
    center : signal returning (n,) arrays (e.g. :class:`Circle` or ``Constant((0, 0))``)
    temperature : signal returning scalars (e.g. ``Constant(1.0)``)
    potential : signal returning scalars (e.g. ``Constant(200.0)``)
    """

    center: Callable
    temperature: Callable
    potential: Callable

    @classmethod
    def regulation(cls, temperature: float, potential: float, dim: int = 2) -> Reference:
        """Center held at the origin, constant T_des and J_des."""
        positive_float("temperature target", temperature)
        positive_float("potential target", potential)
        return cls(Constant((0.0,) * dim), Constant(float(temperature)), Constant(float(potential)))

    def sample(self, t: float) -> ReferenceSample:
        """Evaluate every signal at time ``t`` (s)."""
        c, dc, ddc = self.center(t)
        tt, dtt, _ = self.temperature(t)
        jj, djj, ddjj = self.potential(t)
        return ReferenceSample(
            np.asarray(c, dtype=float),
            np.asarray(dc, dtype=float),
            np.asarray(ddc, dtype=float),
            float(tt),
            float(dtt),
            float(jj),
            float(djj),
            float(ddjj),
        )
