"""Trajectory tracking for differential-drive robots by dynamic feedback linearization.

Each robot is a unicycle

    x' = v cos(th),  y' = v sin(th),  th' = w,

extended by one integrator on the forward speed, ``v = xi``, ``xi' = a``. With
``p = (x, y)`` this makes ``p'' = R(th) (a, xi w)``, which is inverted for a desired
acceleration ``u`` (the law as corrected in the paper's errata):

    u  = p_d'' + Kp (p_d - p) + Kd (p_d' - p'),      p' = xi (cos th, sin th)
    a  =  cos(th) u1 + sin(th) u2
    w  = (-sin(th) u1 + cos(th) u2) / xi

so the position error obeys ``e'' + Kd e' + Kp e = 0``. The law is singular at ``xi = 0``;
:class:`DFLTracker` keeps ``|xi| >= xi_min`` (with its sign) and counts how often it had to.

This module is pure numpy (no physics engine), so it can be tested on the ideal unicycle
(:func:`integrate_unicycle`) and reused with any simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_env.errors import InvalidValueError
from swarm_env.robots.model import RobotModel
from swarm_env.validation import finite_array, positive_float

__all__ = ["DFLTracker", "WheelCommand", "integrate_unicycle", "wheel_command"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class WheelCommand:
    """Wheel speed set-points for N robots.

    Attributes
    ----------
    left, right : (N,) float arrays, rad/s
        Wheel angular speeds; positive drives the robot forward.
    saturated : (N,) bool array
        True where the requested speeds exceeded ``max_wheel_speed`` and were scaled down.
    """

    left: FloatArray
    right: FloatArray
    saturated: NDArray[np.bool_]


class DFLTracker:
    """Vectorised dynamic-feedback-linearization tracker for N unicycles.

    Parameters
    ----------
    num_robots : int
        Number of robots N (>= 1).
    kp : float, default 4.0
        Position gain Kp, 1/s^2.
    kd : float, default 4.0
        Velocity gain Kd, 1/s. With the defaults the error dynamics ``s^2 + 4 s + 4`` have a
        double pole at -2 (critically damped, ~2 s settling). Measured on the ideal unicycle
        tracking ``(5 cos t, 5 sin t)`` from a start 0.32 m and 0.2 rad off, ``xi`` started
        at the reference speed: 1.0e-4 m error after 5 s (``tests/test_tracking.py``); on
        the PyBullet robot at 60 Hz the steady error is ~0.01 m.
    xi_min : float, default 0.1
        Smallest allowed ``|xi|``, m/s. ``w`` divides by ``xi``; near zero the law is
        singular, so ``xi`` is pushed out to ``+-xi_min`` (sign kept, ``+`` for 0) before it is
        used. Each such push is counted in :attr:`guard_count`.

    Raises
    ------
    ValueError
        If ``num_robots`` is not a positive int or a gain / ``xi_min`` is not positive.
    """

    def __init__(
        self, num_robots: int, kp: float = 4.0, kd: float = 4.0, xi_min: float = 0.1
    ) -> None:
        if isinstance(num_robots, bool) or not isinstance(num_robots, (int, np.integer)):
            raise InvalidValueError(f"num_robots must be a positive int, got {num_robots!r}")
        if num_robots < 1:
            raise InvalidValueError(f"num_robots must be a positive int, got {num_robots!r}")
        self.num_robots = int(num_robots)
        self.kp = positive_float("kp", kp)
        self.kd = positive_float("kd", kd)
        self.xi_min = positive_float("xi_min", xi_min)
        self._xi = np.zeros(self.num_robots)
        self._guard_count = np.zeros(self.num_robots, dtype=np.int64)

    @property
    def xi(self) -> FloatArray:
        """Integrator state (commanded forward speed), (N,) array, m/s (a copy)."""
        return self._xi.copy()

    @property
    def guard_count(self) -> NDArray[np.int64]:
        """How many :meth:`command` calls had to push ``|xi|`` up to ``xi_min``, (N,) ints."""
        return self._guard_count.copy()

    def reset(self, xi0: ArrayLike = 0.0) -> None:
        """Set the speed integrator and clear the guard counters.

        Parameters
        ----------
        xi0 : float or (N,) array, m/s
            Initial forward speed; typically the reference speed ``|p_d'(0)|`` so the robot
            does not start at the singularity. Signed (negative drives backwards).

        Raises
        ------
        ValueError
            If ``xi0`` is not finite or has the wrong shape.
        """
        xi = np.asarray(xi0, dtype=float)
        if xi.ndim == 0:
            xi = np.full(self.num_robots, float(xi))
        finite_array("xi0", xi, (self.num_robots,))
        self._xi = xi.copy()
        self._guard_count[:] = 0

    def command(
        self,
        position: ArrayLike,
        heading: ArrayLike,
        ref_pos: ArrayLike,
        ref_vel: ArrayLike,
        ref_acc: ArrayLike,
        dt: float,
        velocity: ArrayLike | None = None,
        speed: ArrayLike | None = None,
        slip: float = 0.0,
    ) -> tuple[FloatArray, FloatArray]:
        """One control step: forward speed and yaw rate to apply for the next ``dt``.

        Parameters
        ----------
        position : (N, 2) array, metres
            Robot reference points (wheel-axle midpoints).
        heading : (N,) array, radians
            Robot headings.
        ref_pos, ref_vel, ref_acc : (N, 2) arrays, m, m/s, m/s^2
            Desired position ``p_d`` and its first two derivatives.
        dt : float, seconds
            Control period; ``xi`` is advanced by explicit Euler, ``xi += a dt``, i.e. the
            returned ``v`` is held over the period (zero-order hold, as a digital
            controller does).
        velocity : (N, 2) array, m/s, optional
            Measured planar velocity to use for ``p'`` in the damping term. ``None`` (the
            default, as in the law) uses the model velocity ``xi (cos th, sin th)``.
        speed : (N,) array, m/s, optional
            Measured forward speed. When given, ``xi`` (the commanded wheel-rim speed) is
            kept within ``slip`` of it before the law is evaluated. On a real (or
            simulated) robot the tyres need some slip to pass force, and a wheel commanded
            far above the body's speed spins: an ``xi`` integrated open-loop then runs
            away from the robot's true speed (wheelspin) and the linearisation no longer
            cancels the true dynamics. ``None`` keeps the ideal law.
        slip : float, m/s
            Largest allowed ``|xi - speed|`` (>= 0). With 0, ``xi`` is reset to the
            measured speed at every call; at a high call rate that throws away the slip
            the tyres need, so the robot falls short of every commanded acceleration
            (``docs/robots.md`` measures it).

        Returns
        -------
        v : (N,) array, m/s
            Forward speed command: ``xi`` after the update, the speed the robot is to
            reach over the period. Commanding the pre-update value would delay every
            acceleration by one period, which a velocity-controlled wheel turns into
            lag the outer swarm loop then amplifies.
        omega : (N,) array, rad/s
            Yaw rate command.

        Raises
        ------
        ValueError
            If an array has the wrong shape or non-finite entries, or ``dt`` is not positive.
        """
        n = self.num_robots
        p = finite_array("position", position, (n, 2))
        th = finite_array("heading", heading, (n,))
        pd = finite_array("ref_pos", ref_pos, (n, 2))
        vd = finite_array("ref_vel", ref_vel, (n, 2))
        ad = finite_array("ref_acc", ref_acc, (n, 2))
        step = positive_float("dt", dt)
        window = positive_float("slip", slip, allow_zero=True)
        if speed is not None:
            speed = finite_array("speed", speed, (n,))
        if velocity is not None:
            velocity = finite_array("velocity", velocity, (n, 2))
        return self.step(p, th, pd, vd, ad, step, velocity, speed, slip=window)

    def step(
        self,
        position: FloatArray,
        heading: FloatArray,
        ref_pos: FloatArray,
        ref_vel: FloatArray,
        ref_acc: FloatArray,
        dt: float,
        velocity: FloatArray | None = None,
        speed: FloatArray | None = None,
        *,
        slip: float | None = 0.0,
        measured_speed: bool = False,
    ) -> tuple[FloatArray, FloatArray]:
        """:meth:`command` without the argument checks (the inner loop's fast path).

        The caller guarantees float arrays of the documented shapes and a positive ``dt``.
        ``measured_speed=True`` takes ``speed`` as the forward component of ``velocity``
        (saving the caller the heading's trigonometry); ``slip=None`` ignores ``speed``.
        """
        c, s = np.cos(heading), np.sin(heading)
        if measured_speed and velocity is not None:
            speed = velocity[:, 0] * c + velocity[:, 1] * s
        xi = self._xi
        if speed is not None and slip is not None:
            xi = np.minimum(np.maximum(xi, speed - slip), speed + slip)
        # Singularity guard: push |xi| up to xi_min, keeping the sign (0 counts as forward).
        low = np.abs(xi) < self.xi_min
        if low.any():
            xi = np.where(low, np.where(xi < 0.0, -self.xi_min, self.xi_min), xi)
            self._guard_count[low] += 1
        if velocity is None:
            vx, vy = xi * c, xi * s
        else:
            vx, vy = velocity[:, 0], velocity[:, 1]
        kp, kd = self.kp, self.kd
        u1 = ref_acc[:, 0] + kp * (ref_pos[:, 0] - position[:, 0]) + kd * (ref_vel[:, 0] - vx)
        u2 = ref_acc[:, 1] + kp * (ref_pos[:, 1] - position[:, 1]) + kd * (ref_vel[:, 1] - vy)
        a = c * u1 + s * u2
        omega = (c * u2 - s * u1) / xi
        self._xi = xi + a * dt
        return self._xi.copy(), omega

    def hold(self, speed: FloatArray, mask: NDArray[np.bool_]) -> None:
        """Set ``xi`` to ``speed`` where ``mask`` (anti-windup when the wheels saturate)."""
        self._xi = np.where(mask, speed, self._xi)

    @staticmethod
    def wheel_speeds(v: ArrayLike, omega: ArrayLike, robot: RobotModel) -> WheelCommand:
        """Convert unicycle commands to wheel speeds, respecting the wheel speed limit.

        ``w_R = (v + w L/2) / r`` and ``w_L = (v - w L/2) / r``. If either wheel of a robot
        exceeds ``max_wheel_speed`` both wheels of that robot are scaled by the same factor,
        which scales ``v`` and ``w`` together: the turning radius ``v / w`` (the path shape)
        is kept and only the speed along it drops.

        Parameters
        ----------
        v : (N,) array, m/s
            Forward speeds.
        omega : (N,) array, rad/s
            Yaw rates.
        robot : RobotModel
            Wheel radius r, axle length L and limit.

        Returns
        -------
        WheelCommand
            Left/right wheel speeds (rad/s) and which robots were saturated.

        Raises
        ------
        ValueError
            If ``v`` and ``omega`` are not finite 1-D arrays of equal length.
        """
        vv = np.atleast_1d(np.asarray(v, dtype=float))
        if vv.ndim != 1:
            raise InvalidValueError(f"v must be a 1-D (N,) array, got shape {vv.shape}")
        ww = finite_array("omega", np.atleast_1d(np.asarray(omega, dtype=float)), vv.shape)
        finite_array("v", vv, vv.shape)
        return wheel_command(vv, ww, robot)


def wheel_command(v: FloatArray, omega: FloatArray, robot: RobotModel) -> WheelCommand:
    """:meth:`DFLTracker.wheel_speeds` without the argument checks (finite (N,) arrays)."""
    half = 0.5 * robot.axle_length
    right = (v + omega * half) / robot.wheel_radius
    left = (v - omega * half) / robot.wheel_radius
    peak = np.maximum(np.abs(left), np.abs(right))
    saturated = peak > robot.max_wheel_speed
    if saturated.any():
        scale = np.where(saturated, robot.max_wheel_speed / np.maximum(peak, 1e-300), 1.0)
        left, right = left * scale, right * scale
    return WheelCommand(left=left, right=right, saturated=saturated)


def integrate_unicycle(pose: ArrayLike, v: ArrayLike, omega: ArrayLike, dt: float) -> FloatArray:
    """Exact motion of unicycles with constant ``v`` and ``omega`` over ``dt``.

    Moves along the circular arc (a straight line for ``omega = 0``) using
    ``chord = v dt sinc(omega dt / 2)`` in the direction ``th + omega dt / 2``, which has no
    division by ``omega``.

    Parameters
    ----------
    pose : (N, 3) array
        ``(x, y, th)`` in metres, metres, radians.
    v : (N,) array or float, m/s
        Forward speeds.
    omega : (N,) array or float, rad/s
        Yaw rates.
    dt : float, seconds
        Duration (> 0).

    Returns
    -------
    (N, 3) array
        New poses; headings wrapped to [-pi, pi).

    Raises
    ------
    ValueError
        On wrong shapes, non-finite values or non-positive ``dt``.
    """
    q = np.asarray(pose, dtype=float)
    if q.ndim != 2 or q.shape[1] != 3:
        raise InvalidValueError(f"pose must be an (N, 3) array, got shape {q.shape}")
    q = finite_array("pose", q, q.shape)
    n = q.shape[0]
    vv = finite_array("v", np.broadcast_to(np.asarray(v, dtype=float), (n,)), (n,))
    ww = finite_array("omega", np.broadcast_to(np.asarray(omega, dtype=float), (n,)), (n,))
    step = positive_float("dt", dt)
    half_turn = 0.5 * ww * step
    chord = vv * step * np.sinc(half_turn / np.pi)  # np.sinc(x) = sin(pi x) / (pi x)
    mid = q[:, 2] + half_turn
    out = np.empty_like(q)
    out[:, 0] = q[:, 0] + chord * np.cos(mid)
    out[:, 1] = q[:, 1] + chord * np.sin(mid)
    out[:, 2] = np.mod(q[:, 2] + ww * step + np.pi, 2.0 * np.pi) - np.pi
    return out
