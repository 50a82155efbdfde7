"""DFL tracker on the ideal unicycle (pure numpy, no physics engine)."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_env.robots.model import RobotModel
from swarm_env.robots.tracking import DFLTracker, WheelCommand, integrate_unicycle

ROBOT = RobotModel(wheel_radius=0.1, axle_length=0.34, max_wheel_speed=100.0, body_radius=0.25)


def circle(t: float, n: int = 1, radius: float = 5.0):
    """Reference (5 cos t, 5 sin t) and its derivatives, repeated for n robots."""
    c, s = np.cos(t), np.sin(t)
    pos = np.tile([radius * c, radius * s], (n, 1))
    vel = np.tile([-radius * s, radius * c], (n, 1))
    acc = np.tile([-radius * c, -radius * s], (n, 1))
    return pos, vel, acc


def simulate(kp, kd, start, duration, dt=5e-3, xi0=5.0):
    """Track the circle on the exact unicycle; return times and position errors (K, N)."""
    start = np.atleast_2d(np.asarray(start, dtype=float))
    n = start.shape[0]
    tracker = DFLTracker(n, kp=kp, kd=kd)
    tracker.reset(xi0)
    pose = start.copy()
    times, errors = [], []
    for k in range(int(round(duration / dt))):
        t = k * dt
        pd, vd, ad = circle(t, n)
        times.append(t)
        errors.append(np.linalg.norm(pose[:, :2] - pd, axis=1))
        v, omega = tracker.command(pose[:, :2], pose[:, 2], pd, vd, ad, dt)
        pose = integrate_unicycle(pose, v, omega, dt)
    return np.array(times), np.array(errors), tracker


PERTURBED = [5.3, -0.1, np.pi / 2 + 0.2]  # 0.32 m and 0.2 rad off the reference at t = 0


def slowest_rate(kp: float, kd: float) -> float:
    """Slowest decay rate of e'' + kd e' + kp e = 0 (real parts of the roots)."""
    return float(-np.max(np.roots([1.0, kd, kp]).real))


@pytest.mark.parametrize(("kp", "kd"), [(4.0, 5.0), (9.0, 10.0), (16.0, 10.0)])
def test_error_decays_at_the_rate_the_gains_set(kp, kd):
    # Distinct real roots at least 4x apart: after t = 2 the slow mode dominates and
    # log|e| is a straight line of slope -rate.
    times, errors, tracker = simulate(kp, kd, PERTURBED, duration=8.0)
    window = (times >= 2.0) & (times <= 8.0)
    slope = np.polyfit(times[window], np.log(errors[window, 0]), 1)[0]
    expected = slowest_rate(kp, kd)
    assert slope == pytest.approx(-expected, rel=0.2)
    assert tracker.guard_count[0] == 0


def test_default_gains_critically_damped_rate_and_final_error():
    # kp = kd = 4: double pole at -2, e ~ (A + B t) exp(-2 t); the polynomial factor
    # flattens the log-slope to -2 + 1/t, still within 20 % of 2 over [3, 8] s.
    tracker = DFLTracker(1)
    assert (tracker.kp, tracker.kd) == (4.0, 4.0)
    assert slowest_rate(4.0, 4.0) == pytest.approx(2.0)
    times, errors, _ = simulate(4.0, 4.0, PERTURBED, duration=8.0)
    window = (times >= 3.0) & (times <= 8.0)
    slope = np.polyfit(times[window], np.log(errors[window, 0]), 1)[0]
    assert slope == pytest.approx(-2.0, rel=0.2)
    at_5s = errors[np.searchsorted(times, 5.0), 0]
    assert errors[0, 0] > 0.3
    assert at_5s < 1e-3  # measured 1.0e-4 m


def test_exact_start_stays_on_the_reference():
    start = [5.0, 0.0, np.pi / 2]
    _, errors, _ = simulate(4.0, 4.0, start, duration=3.0)
    assert errors.max() < 1e-3


def test_control_rate_60hz_still_converges():
    # Coarse steps (zero-order hold at 60 Hz, Euler on xi) only add a small bias.
    _, errors, _ = simulate(4.0, 4.0, PERTURBED, duration=6.0, dt=1 / 60)
    assert errors[-1, 0] < 1e-3


def test_xi_guard_starting_at_zero_speed():
    tracker = DFLTracker(3, xi_min=0.1)
    tracker.reset(0.0)
    pd, vd, ad = circle(0.0, 3)
    pos = pd + [[0.2, 0.0], [0.0, -0.3], [0.0, 0.0]]
    v, omega = tracker.command(pos, np.zeros(3), pd, vd, ad, 0.01)
    assert np.all(np.isfinite(v)) and np.all(np.isfinite(omega))
    # heading 0: a = u_x with p' = xi_min (1, 0) after the push to +xi_min
    a = ad[:, 0] + tracker.kp * (pd - pos)[:, 0] + tracker.kd * (vd[:, 0] - 0.1)
    np.testing.assert_allclose(v, 0.1 + a * 0.01)
    np.testing.assert_array_equal(tracker.guard_count, [1, 1, 1])
    # Negative speeds keep their sign.
    tracker.reset([-0.01, 0.05, 2.0])
    v, _ = tracker.command(pos, np.zeros(3), pd, vd, ad, 0.01)
    guarded = np.array([-0.1, 0.1, 2.0])
    a = ad[:, 0] + tracker.kp * (pd - pos)[:, 0] + tracker.kd * (vd[:, 0] - guarded)
    np.testing.assert_allclose(v, guarded + a * 0.01)
    np.testing.assert_array_equal(tracker.guard_count, [1, 1, 0])


def test_xi_zero_start_still_tracks():
    # Starting from rest at the singularity: the guard lets the integrator build speed.
    _, errors, tracker = simulate(4.0, 4.0, PERTURBED, duration=10.0, xi0=0.0)
    assert np.all(np.isfinite(errors))
    assert errors[-1, 0] < 1e-2
    assert tracker.guard_count[0] >= 1


def test_measured_velocity_option_matches_model_on_ideal_unicycle():
    tracker_a, tracker_b = DFLTracker(1), DFLTracker(1)
    tracker_a.reset(3.0)
    tracker_b.reset(3.0)
    th = np.array([0.4])
    pd, vd, ad = circle(0.3)
    pos = pd + 0.1
    velocity = 3.0 * np.stack([np.cos(th), np.sin(th)], axis=1)
    a = tracker_a.command(pos, th, pd, vd, ad, 0.01)
    b = tracker_b.command(pos, th, pd, vd, ad, 0.01, velocity=velocity)
    np.testing.assert_allclose(a, b)
    c = DFLTracker(1)
    c.reset(3.0)
    out = c.command(pos, th, pd, vd, ad, 0.01, velocity=velocity + 1.0)
    assert not np.allclose(out[1], a[1])


def test_command_closed_form():
    tracker = DFLTracker(1, kp=2.0, kd=3.0)
    tracker.reset(1.5)
    th = 0.7
    p, pd, vd, ad = np.array([[1.0, 2.0]]), np.array([[1.5, 1.0]]), [[0.3, -0.2]], [[0.1, 0.4]]
    v, omega = tracker.command(p, [th], pd, vd, ad, 0.02)
    pdot = 1.5 * np.array([np.cos(th), np.sin(th)])
    u = np.array(ad[0]) + 2.0 * (pd[0] - p[0]) + 3.0 * (np.array(vd[0]) - pdot)
    a = np.cos(th) * u[0] + np.sin(th) * u[1]
    assert v[0] == pytest.approx(1.5 + a * 0.02)  # the speed to reach over the period
    assert omega[0] == pytest.approx((-np.sin(th) * u[0] + np.cos(th) * u[1]) / 1.5)
    assert tracker.xi[0] == pytest.approx(1.5 + a * 0.02)


def test_vectorised_equals_per_robot_loop():
    rng = np.random.default_rng(7)
    n = 6
    pos, th = rng.normal(size=(n, 2)) * 3, rng.uniform(-np.pi, np.pi, n)
    pd, vd, ad = rng.normal(size=(n, 2)), rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
    xi0 = rng.uniform(-3, 3, n)
    xi0[0] = 0.0  # include a guarded robot
    many = DFLTracker(n)
    many.reset(xi0)
    v_all, w_all = many.command(pos, th, pd, vd, ad, 0.05)
    for i in range(n):
        one = DFLTracker(1)
        one.reset(xi0[i])
        v, w = one.command(
            pos[i : i + 1], th[i : i + 1], pd[i : i + 1], vd[i : i + 1], ad[i : i + 1], 0.05
        )
        assert v[0] == pytest.approx(v_all[i], abs=1e-12)
        assert w[0] == pytest.approx(w_all[i], abs=1e-12)
        assert one.xi[0] == pytest.approx(many.xi[i], abs=1e-12)
    wheels_all = DFLTracker.wheel_speeds(v_all * 20, w_all * 20, ROBOT)
    for i in range(n):
        one = DFLTracker.wheel_speeds(v_all[i : i + 1] * 20, w_all[i : i + 1] * 20, ROBOT)
        assert one.left[0] == pytest.approx(wheels_all.left[i])
        assert one.right[0] == pytest.approx(wheels_all.right[i])
        assert one.saturated[0] == wheels_all.saturated[i]


def test_wheel_speeds_closed_form():
    v, omega = np.array([1.0, 0.0, 2.0, -1.0]), np.array([0.0, 2.0, -1.0, 0.5])
    cmd = DFLTracker.wheel_speeds(v, omega, ROBOT)
    assert isinstance(cmd, WheelCommand)
    np.testing.assert_allclose(cmd.right, (v + omega * 0.17) / 0.1)
    np.testing.assert_allclose(cmd.left, (v - omega * 0.17) / 0.1)
    assert not cmd.saturated.any()
    # Round trip back to the unicycle.
    np.testing.assert_allclose(0.1 * (cmd.left + cmd.right) / 2, v)
    np.testing.assert_allclose(0.1 * (cmd.right - cmd.left) / 0.34, omega)


def test_wheel_saturation_keeps_turning_radius_and_flags_exactly():
    rng = np.random.default_rng(3)
    v = rng.uniform(-15, 15, 50)
    omega = rng.uniform(-20, 20, 50)
    v[0], omega[0] = 10.0, 0.0  # exactly at the limit: not saturated
    cmd = DFLTracker.wheel_speeds(v, omega, ROBOT)
    peak_requested = np.maximum(np.abs(v - omega * 0.17), np.abs(v + omega * 0.17)) / 0.1
    np.testing.assert_array_equal(cmd.saturated, peak_requested > 100.0)
    assert 0 < cmd.saturated.sum() < 50
    assert np.all(np.maximum(np.abs(cmd.left), np.abs(cmd.right)) <= 100.0 + 1e-9)
    sat = cmd.saturated
    assert np.allclose(np.maximum(np.abs(cmd.left[sat]), np.abs(cmd.right[sat])), 100.0)
    v_out = 0.1 * (cmd.left + cmd.right) / 2
    w_out = 0.1 * (cmd.right - cmd.left) / 0.34
    # Same factor on v and omega: v/omega (turning radius) and the signs are kept.
    np.testing.assert_allclose(v_out * omega, w_out * v, atol=1e-9)
    assert np.all(np.sign(v_out) == np.sign(v)) and np.all(np.sign(w_out) == np.sign(omega))
    np.testing.assert_allclose(v_out[~sat], v[~sat])


def test_integrate_unicycle_exact_arc_and_straight_line():
    pose = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, np.pi / 2]])
    out = integrate_unicycle(pose, [1.0, 2.0], [np.pi, 0.0], 1.0)
    # Half a turn on a circle of radius 1/pi: ends 2/pi to the left, heading pi.
    np.testing.assert_allclose(out[0, :2], [0.0, 2.0 / np.pi], atol=1e-12)
    assert abs(abs(out[0, 2]) - np.pi) < 1e-12
    np.testing.assert_allclose(out[1], [1.0, 4.0, np.pi / 2], atol=1e-12)
    # Many small steps equal one big step (exact for constant inputs).
    small = pose.copy()
    for _ in range(100):
        small = integrate_unicycle(small, [1.0, 2.0], [np.pi, 0.0], 0.01)
    np.testing.assert_allclose(small[:, :2], out[:, :2], atol=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"num_robots": 0}, "num_robots"),
        ({"num_robots": 2.5}, "num_robots"),
        ({"num_robots": 1, "kp": -1.0}, "kp"),
        ({"num_robots": 1, "kd": 0.0}, "kd"),
        ({"num_robots": 1, "xi_min": float("nan")}, "xi_min"),
    ],
)
def test_constructor_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DFLTracker(**kwargs)


def test_command_rejects_bad_inputs():
    tracker = DFLTracker(2)
    tracker.reset(1.0)
    good = dict(
        position=np.zeros((2, 2)),
        heading=np.zeros(2),
        ref_pos=np.ones((2, 2)),
        ref_vel=np.ones((2, 2)),
        ref_acc=np.zeros((2, 2)),
        dt=0.01,
    )
    for name, bad in [
        ("position", np.zeros((3, 2))),
        ("heading", np.zeros((2, 1))),
        ("ref_pos", np.full((2, 2), np.nan)),
        ("ref_vel", np.zeros(2)),
        ("ref_acc", np.zeros((2, 3))),
        ("dt", 0.0),
        ("dt", -0.1),
        ("velocity", np.zeros((1, 2))),
    ]:
        with pytest.raises(ValueError, match=name):
            tracker.command(**{**good, name: bad})
    with pytest.raises(ValueError, match="xi0"):
        tracker.reset([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="omega"):
        DFLTracker.wheel_speeds([1.0, 2.0], [1.0], ROBOT)
    with pytest.raises(ValueError, match="dt"):
        integrate_unicycle(np.zeros((1, 3)), 1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="pose"):
        integrate_unicycle(np.zeros((1, 2)), 1.0, 0.0, 0.1)
