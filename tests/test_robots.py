"""PyBullet robot world, URDF-derived robot model and asset lookup."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest
from swarm_env.assets import asset_path, available_assets

from swarm_env.robots.model import RobotModel
from swarm_env.robots.tracking import DFLTracker, integrate_unicycle
from swarm_env.robots.world import RobotState, RobotWorld

URDF_TEXT = asset_path("diffdrive.urdf").read_text()


@pytest.fixture
def world():
    with RobotWorld(1) as w:
        yield w


def wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


# ---------------------------------------------------------------- assets and model
def test_asset_path_finds_the_robot_and_names_missing_assets():
    path = asset_path("diffdrive.urdf")
    assert path.is_file() and path.is_absolute()
    assert "diffdrive.urdf" in available_assets()
    with pytest.raises(FileNotFoundError, match=r"nope\.urdf.*diffdrive\.urdf"):
        asset_path("nope.urdf")
    for bad in ("../diffdrive.urdf", "", "a/b.urdf"):
        with pytest.raises(ValueError, match="plain file name"):
            asset_path(bad)


def test_robot_model_reads_the_urdf_numbers():
    model = RobotModel.from_urdf()
    # The values written in diffdrive.urdf.
    assert model.wheel_radius == pytest.approx(0.10)
    assert model.axle_length == pytest.approx(0.30)
    assert model.max_wheel_speed == pytest.approx(100.0)
    # the wheels (joint at 0.15 m, sphere of 0.10 m) reach past the chassis' half diagonal
    assert model.body_radius == pytest.approx(max(0.5 * np.hypot(0.32, 0.24), 0.15 + 0.10))
    assert model.max_speed == pytest.approx(10.0)
    assert model.urdf_path == asset_path("diffdrive.urdf")


def test_editing_a_urdf_copy_changes_the_model(tmp_path):
    text = URDF_TEXT.replace('radius="0.10"', 'radius="0.12"')  # both wheel shapes
    text = text.replace('xyz="0 0.15 0"', 'xyz="0 0.21 0"')
    text = text.replace('xyz="0 -0.15 0"', 'xyz="0 -0.21 0"')
    text = text.replace('velocity="100.0"', 'velocity="50.0"')
    text = text.replace('<box size="0.32 0.24 0.10"/>', '<box size="0.60 0.80 0.10"/>')
    urdf = tmp_path / "edited.urdf"
    urdf.write_text(text)
    model = RobotModel.from_urdf(urdf)
    assert model.wheel_radius == pytest.approx(0.12)
    assert model.axle_length == pytest.approx(0.42)
    assert model.max_wheel_speed == pytest.approx(50.0)
    assert model.body_radius == pytest.approx(0.5)
    assert model.urdf_path == urdf.resolve()


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ('name="left_wheel_joint"', 'name="lw"', "left_wheel_joint"),
        ('velocity="100.0"', 'velocity="-1"', "max_wheel_speed"),
        ('<sphere radius="0.10"/>', '<sphere radius="0.11"/>', "disagree"),
        ('type="continuous"', 'type="prismatic"', "allowed"),
        ("</robot>", "", "not valid XML"),
    ],
)
def test_malformed_urdf_is_rejected(tmp_path, old, new, match):
    assert old in URDF_TEXT
    urdf = tmp_path / "bad.urdf"
    urdf.write_text(URDF_TEXT.replace(old, new, 1))
    with pytest.raises(ValueError, match=match):
        RobotModel.from_urdf(urdf)


def test_robot_model_validates_fields(tmp_path):
    with pytest.raises(ValueError, match="wheel_radius"):
        RobotModel(wheel_radius=-0.1, axle_length=0.3, max_wheel_speed=10, body_radius=0.2)
    with pytest.raises(ValueError, match="body_radius"):
        RobotModel(wheel_radius=0.1, axle_length=0.3, max_wheel_speed=10, body_radius="x")
    with pytest.raises(FileNotFoundError):
        RobotModel.from_urdf(tmp_path / "missing.urdf")


# ---------------------------------------------------------------- world basics
def test_world_validates_arguments():
    for bad in (0, 2.5, True, -240):
        with pytest.raises(ValueError, match="physics_hz"):
            RobotWorld(1, physics_hz=bad)
    with pytest.raises(ValueError, match="num_robots"):
        RobotWorld(0)
    kinematic = RobotModel(wheel_radius=0.1, axle_length=0.3, max_wheel_speed=10, body_radius=0.2)
    with pytest.raises(ValueError, match="urdf_path"):
        RobotWorld(1, robot=kinematic)


def test_substeps(world):
    assert world.substeps(1 / 60) == 4
    assert world.substeps(1 / 240) == 1
    assert world.substeps(0.5) == 120
    for bad in (0.01, 1 / 100, 0.0, -1 / 60, float("nan")):
        with pytest.raises(ValueError, match="control_period"):
            world.substeps(bad)


def test_state_shapes_fresh_arrays_and_reset(world):
    world.reset([[1.0, -2.0]], [0.7])
    assert world.time == 0.0
    state = world.state()
    assert isinstance(state, RobotState)
    assert state.position.shape == (1, 2) and state.velocity.shape == (1, 2)
    assert state.heading.shape == (1,) and state.yaw_rate.shape == (1,)
    np.testing.assert_allclose(state.position, [[1.0, -2.0]], atol=1e-9)
    assert state.heading[0] == pytest.approx(0.7)
    state.position[:] = 99.0
    assert world.state().position[0, 0] == pytest.approx(1.0)
    world.step(24)
    assert world.time == pytest.approx(0.1)
    # At rest it stays put (measured drift 4e-5 m in 1 s).
    world.step(216)
    rest = world.state()
    np.testing.assert_allclose(rest.position, [[1.0, -2.0]], atol=1e-3)
    assert abs(rest.heading[0] - 0.7) < 1e-3
    with pytest.raises(ValueError, match="positions"):
        world.reset(np.zeros((2, 2)), [0.0])
    with pytest.raises(ValueError, match="headings"):
        world.reset(np.zeros((1, 2)), [np.inf])
    with pytest.raises(ValueError, match="max_wheel_speed"):
        world.reset(np.zeros((1, 2)), [0.0], speeds=[20.0])
    with pytest.raises(ValueError, match="left"):
        world.set_wheel_speeds([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="n must be"):
        world.step(0)


def test_close_is_idempotent_and_disconnects():
    w = RobotWorld(2)
    cid = w.client_id
    assert p.getConnectionInfo(physicsClientId=cid)["isConnected"] == 1
    w.close()
    w.close()
    assert w.closed
    assert p.getConnectionInfo(physicsClientId=cid)["isConnected"] == 0
    with pytest.raises(RuntimeError, match="closed"):
        w.state()
    with RobotWorld(1) as w2:
        cid2 = w2.client_id
    assert p.getConnectionInfo(physicsClientId=cid2)["isConnected"] == 0
    del w2  # __del__ after close is a no-op


def test_each_robot_gets_its_own_colour():
    with RobotWorld(6) as w:
        assert len(set(w.robot_colors)) == 6
        cid = w.client_id
        for body, rgb in zip(w.body_ids, w.robot_colors, strict=True):
            chassis = [s for s in p.getVisualShapeData(body, physicsClientId=cid) if s[1] == -1]
            np.testing.assert_allclose(chassis[0][7][:3], np.array(rgb) / 255, atol=1e-6)


def test_urdf_friction_and_motor_torque_reach_the_engine(world):
    cid, body = world.client_id, world.body_ids[0]
    names = {
        p.getJointInfo(body, j, physicsClientId=cid)[12].decode(): j
        for j in range(p.getNumJoints(body, physicsClientId=cid))
    }
    assert p.getDynamicsInfo(body, names["rear_caster"], physicsClientId=cid)[1] == pytest.approx(
        0.01
    )
    assert p.getDynamicsInfo(body, names["left_wheel"], physicsClientId=cid)[1] == pytest.approx(
        2.0
    )
    info = p.getJointInfo(body, names["left_wheel"], physicsClientId=cid)
    assert info[10] == pytest.approx(3.0) and info[11] == pytest.approx(100.0)


# ---------------------------------------------------------------- physics vs kinematics
@pytest.mark.parametrize(
    ("left", "right"),
    [(10.0, 10.0), (20.0, 25.0), (-10.0, 10.0), (40.0, 45.0), (60.0, 62.0)],
)
def test_fixed_wheel_speeds_follow_unicycle_kinematics(world, left, right):
    # Started already rolling at the commanded speeds (no acceleration transient), the robot
    # follows the exact unicycle arc for 2 s. Measured worst case over these cases:
    # 0.017 m (at 4.25 m/s, i.e. 0.2 % of the 8.5 m travelled) and 0.015 deg. The residual
    # is contact compliance / solver slip, so the tolerance is 0.05 m and 0.5 deg. The
    # cases stay below 6.5 m/s^2 of lateral acceleration; beyond ~10 m/s^2 the tyres slide.
    model = world.robot
    v = model.wheel_radius * (left + right) / 2
    omega = model.wheel_radius * (right - left) / model.axle_length
    start = np.array([[1.0, -2.0, 0.3]])
    world.reset(start[:, :2], start[:, 2], speeds=[v], yaw_rates=[omega])
    world.set_wheel_speeds([left], [right])
    pose = start.copy()
    worst_pos = worst_head = 0.0
    for _ in range(2 * world.physics_hz):
        world.step()
        pose = integrate_unicycle(pose, v, omega, world.dt)
        state = world.state()
        worst_pos = max(worst_pos, float(np.linalg.norm(state.position[0] - pose[0, :2])))
        worst_head = max(worst_head, float(abs(wrap(state.heading[0] - pose[0, 2]))))
    assert worst_pos < 0.05
    assert np.degrees(worst_head) < 0.5
    assert state.yaw_rate[0] == pytest.approx(omega, abs=0.02)
    assert np.linalg.norm(state.velocity[0]) == pytest.approx(abs(v), abs=0.02)


def test_start_from_rest_lags_by_the_motor_torque_limit(world):
    # From rest a speed step is limited by the URDF motor torque: the robot (mass m, both
    # wheels' spin inertia I) accelerates at most at a = 2 tau / (r (m + 2 I / r^2)), so it
    # ends at least v^2 / (2 a) behind the kinematic prediction, and goes straight. With
    # tau = 3 N m the launch also slips a little (the load shifts onto the rear caster):
    # measured lag 0.086 m against the 0.060 m no-slip bound.
    cid, body = world.client_id, world.body_ids[0]
    links = range(-1, p.getNumJoints(body, physicsClientId=cid))
    masses = [p.getDynamicsInfo(body, j, physicsClientId=cid)[0] for j in links]
    inertia = p.getDynamicsInfo(body, 0, physicsClientId=cid)[2][1]
    torque = p.getJointInfo(body, 0, physicsClientId=cid)[10]
    r = world.robot.wheel_radius
    accel = 2 * torque / (r * (sum(masses) + 2 * inertia / r**2))
    world.reset([[0.0, 0.0]], [0.0])
    world.set_wheel_speeds([10.0], [10.0])
    world.step(2 * world.physics_hz)
    state = world.state()
    v = 10.0 * r
    lag = 2.0 * v - state.position[0, 0]
    assert v**2 / (2 * accel) <= lag <= 1.6 * v**2 / (2 * accel)
    assert abs(state.position[0, 1]) < 1e-3
    assert abs(np.degrees(state.heading[0])) < 0.1


def test_tracks_the_circle_in_pybullet():
    # Tracker at 60 Hz, wheel commands held for 4 physics steps at 240 Hz, robot started
    # 0.36 m and 0.2 rad off the circle at the reference speed. Measured: error < 0.01 m
    # after 3 s (steady 0.009 m; the residual is the 60 Hz zero-order hold).
    with RobotWorld(1) as w:
        tracker = DFLTracker(1)
        period = 1 / 60
        substeps = w.substeps(period)
        w.reset([[5.3, -0.2]], [np.pi / 2 + 0.2], speeds=[5.0], yaw_rates=[1.0])
        tracker.reset(5.0)
        errors, saturated = [], 0
        for k in range(int(round(2 * np.pi / period))):
            t = k * period
            ref = 5.0 * np.array([[np.cos(t), np.sin(t)]])
            vel = 5.0 * np.array([[-np.sin(t), np.cos(t)]])
            state = w.state()
            errors.append(float(np.linalg.norm(state.position[0] - ref[0])))
            v, omega = tracker.command(state.position, state.heading, ref, vel, -ref, period)
            cmd = tracker.wheel_speeds(v, omega, w.robot)
            saturated += int(cmd.saturated.sum())
            w.set_wheel_speeds(cmd.left, cmd.right)
            w.step(substeps)
    errors = np.array(errors)
    steady = errors[int(3 / period) :]
    assert errors[0] > 0.3
    assert steady.max() < 0.05
    assert saturated == 0 and tracker.guard_count[0] == 0


def test_two_worlds_do_not_interfere():
    def drive(w, left, right):
        w.set_wheel_speeds(left, right)
        w.step(4)
        s = w.state()
        return np.concatenate([s.position.ravel(), s.heading, s.velocity.ravel(), s.yaw_rate])

    start = np.array([[0.0, 0.0], [3.0, 1.0]])
    commands = [(np.array([10.0 + k, 5.0]), np.array([12.0, 5.0 + k])) for k in range(30)]
    with RobotWorld(2) as alone:
        alone.reset(start, [0.0, 1.0])
        reference = [drive(alone, *c) for c in commands]
    with RobotWorld(2) as a, RobotWorld(2) as b:
        assert a.client_id != b.client_id
        a.reset(start, [0.0, 1.0])
        b.reset(start + 5.0, [2.0, -1.0])
        for (left, right), expected in zip(commands, reference, strict=True):
            got = drive(a, left, right)
            drive(b, -left, right * 0.5)  # different commands in the other world
            np.testing.assert_array_equal(got, expected)
