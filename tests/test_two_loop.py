"""The two-loop scheme: windows, re-initialisation, honest tracking errors, gains."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarm_env.errors import InvalidValueError
from swarm_env.robots.two_loop import TwoLoopConfig, hermite_basis
from swarm_env.scenarios.wmr_circle import WmrConfig, build_two_loop


def _run(ticks: int, **loop):
    cfg = WmrConfig(seed=1001, loop=dataclasses.replace(TwoLoopConfig(), **loop))
    two = build_two_loop(cfg)
    try:
        two.reset(*cfg.initial_state(np.random.default_rng(cfg.seed)))
        records = []
        for _ in range(ticks):
            x_before = two.next_state()[0].copy()
            records.append((x_before, two.tick()))
    finally:
        two.world.close()
    return records


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"window": 0.03}, "window=0.03 s must be a whole number of control periods"),
        ({"window": 0.0}, "window must be a finite number > 0"),
        ({"window": -0.1}, "window must be"),
        ({"kp": 0.0}, "kp must be a finite number > 0"),
        ({"kd": -1.0}, "kd must be a finite number > 0"),
        ({"tracker_hz": 90}, "tracker_hz=90 must be a multiple of control_hz=60"),
        ({"tracker_hz": 480}, "divides physics_hz=240"),
        ({"control_hz": 70}, "control_hz=70 must divide physics_hz=240"),
        ({"slip": -0.1}, "slip"),
    ],
)
def test_config_errors_name_the_field(kwargs, match):
    with pytest.raises(InvalidValueError, match=match):
        TwoLoopConfig(**kwargs)


def test_window_of_whole_ticks_is_accepted_and_counted():
    assert TwoLoopConfig(window=0.1).ticks_per_window == 6
    assert TwoLoopConfig(window=1 / 60).ticks_per_window == 1
    assert TwoLoopConfig(tracker_hz=120).tracker_steps == 2


def test_hermite_basis_reproduces_quintics_and_their_derivatives():
    rng = np.random.default_rng(0)
    coef = rng.normal(size=6)
    h = 0.05

    def poly(t, d=0):
        return np.polyval(np.polyder(coef, d) if d else coef, t)

    knots = np.array([poly(0), h * poly(0, 1), h * h * poly(0, 2), h * h * poly(h, 2),
                      h * poly(h, 1), poly(h)])  # fmt: skip
    s = np.linspace(0, 1, 7)
    p, dp, ddp = hermite_basis(s)
    np.testing.assert_allclose(p @ knots, poly(s * h), atol=1e-12)
    np.testing.assert_allclose(dp @ knots / h, poly(s * h, 1), atol=1e-10)
    np.testing.assert_allclose(ddp @ knots / h**2, poly(s * h, 2), atol=1e-8)


def test_model_runs_ahead_and_is_reinitialised_at_each_window_start():
    records = _run(13, window=0.1)  # windows of 6 ticks: starts at ticks 0, 6, 12
    starts = [tick.window_start for _, tick in records]
    assert starts == [k % 6 == 0 for k in range(13)]
    for k, (_, tick) in enumerate(records):
        gap = np.abs(tick.member_position - tick.robots.position).max()
        if tick.window_start:
            assert gap == 0.0  # step 3: the members start from the robots
        elif k % 6 >= 2:
            assert gap > 1e-6  # inside a window the model does not see the robots


def test_tracking_errors_are_measured_at_every_tracker_step_against_the_plan():
    records = _run(12, window=0.1)
    for _, tick in records:
        assert tick.tracking_errors.shape == (4, 6)  # 240 Hz tracker, 60 Hz ticks
        assert np.all(tick.tracking_errors > 0)
        # the last error is the robot against the planned position at the tick's end
        d = np.linalg.norm(tick.robots_next.position - tick.member_next, axis=1)
        np.testing.assert_allclose(tick.tracking_errors[-1], d, rtol=1e-12)
    late = np.array([t.tracking_errors for _, t in records[6:]])
    first = np.array([t.tracking_errors for _, t in records[:1]])
    assert late.max() > first.max()  # errors build up over a window, honestly


def _circle_offset_errors(kp: float, kd: float, seconds: float = 1.0) -> np.ndarray:
    """A PyBullet robot on the 5 m circle at 5 m/s, started 5 cm outside it, tracked at
    240 Hz with the traction window: its distance to the reference every tracker step."""
    from swarm_env.robots.tracking import DFLTracker, wheel_command
    from swarm_env.robots.world import RobotWorld

    h = 1 / 240
    with RobotWorld(1) as world:
        tracker = DFLTracker(1, kp, kd)
        world.reset([[5.05, 0.0]], [np.pi / 2], speeds=[5.0], yaw_rates=[1.0])
        tracker.reset(5.0)
        errors = []
        for k in range(int(round(seconds / h))):
            t = k * h
            ref = 5.0 * np.array([[np.cos(t), np.sin(t)]])
            vel = 5.0 * np.array([[-np.sin(t), np.cos(t)]])
            st = world.measure()
            errors.append(float(np.linalg.norm(st.position[0] - ref[0])))
            v, omega = tracker.step(
                st.position, st.heading, ref, vel, -ref, h, st.velocity, slip=0.03,
                measured_speed=True,
            )  # fmt: skip
            cmd = wheel_command(v, omega, world.robot)
            world.drive(cmd.left, cmd.right)
            world.step(1)
    return np.array(errors)


def test_the_gains_set_how_fast_a_robot_closes_an_offset():
    # e'' + kd e' + kp e = 0 keeps (1 + p t) exp(-p t) of an offset at a double pole -p:
    # after 0.5 s, 74 % for kp = kd = 4 (p = 2) and 20 % for kp = 36, kd = 12 (p = 6).
    soft = _circle_offset_errors(4.0, 4.0)
    stiff = _circle_offset_errors(36.0, 12.0)
    at = 120  # 0.5 s
    assert soft[0] == pytest.approx(0.05, abs=1e-3) and stiff[0] == pytest.approx(0.05, abs=1e-3)
    assert 0.55 < soft[at] / soft[0] < 0.9
    assert stiff[at] / stiff[0] < 0.35
    assert stiff[-1] < 0.01  # closed within a second


def test_the_gains_change_the_two_loop_tracking_error():
    # The inner loop acts: different gains give different robot paths and errors (with
    # one-tick windows and a 60 Hz tracker the first build's runs were bit-identical).
    soft = np.array([t.tracking_errors for _, t in _run(120, kp=4.0, kd=4.0)])
    stiff = np.array([t.tracking_errors for _, t in _run(120, kp=100.0, kd=20.0)])
    assert not np.allclose(soft, stiff, rtol=1e-3, atol=0.0)
    assert soft.min() > 0 and stiff.min() > 0
    # and in the direction the gains set: the stiffer law tracks closer (over 2 s: RMSE
    # 0.86 against 0.88 mm; the traction window and the window re-initialisation bound
    # what any gain can do; the worst tick, 7.0 mm stiff and 6.2 soft, is set by the transient's
    # traction window, not the gains)
    assert np.sqrt(np.mean(stiff**2)) < 0.99 * np.sqrt(np.mean(soft**2))


def test_same_seed_same_ticks():
    a = _run(20)
    b = _run(20)
    for (_, ta), (_, tb) in zip(a, b, strict=True):
        assert np.array_equal(ta.robots_next.position, tb.robots_next.position)
        assert np.array_equal(ta.step.u, tb.step.u)
