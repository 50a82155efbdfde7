"""EnergeticSwarm-v0 beyond the shared env checks: two-loop options, copies, pickles."""

from __future__ import annotations

import copy
import pickle

import gymnasium
import numpy as np
import pytest

import swarm_env
from swarm_env.core.safety import SafetyConfig
from swarm_env.envs.robot_env import EnergeticSwarmEnv


def _steps(env, n, seed=0):
    out = []
    for k in range(n):
        action = np.random.default_rng(seed + k).uniform(-1, 1, 4).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        out.append((obs, reward, info["robot_min_distance"], info["robot_tracking_error"]))
    return out


def test_two_loop_options_reach_the_loop_and_bad_values_raise():
    env = EnergeticSwarmEnv(window=0.05, kp=20.0, kd=9.0, tracker_hz=120, safety=False)
    try:
        loop = env.config.loop
        assert (loop.window, loop.kp, loop.kd, loop.tracker_hz) == (0.05, 20.0, 9.0, 120)
        assert env.config.safety is None
        env.reset(seed=1)
        assert env.loop.tracker.kp == 20.0 and env.loop.config.ticks_per_window == 3
        starts = [env.step(np.zeros(4, np.float32))[4]["window_start"] for _ in range(6)]
        assert starts == [True, False, False, True, False, False]
    finally:
        env.close()
    custom = SafetyConfig(distance=0.8, rate=2.0, acceleration=9.0)
    assert EnergeticSwarmEnv(safety=custom).config.safety == custom
    with pytest.raises(ValueError, match="whole number of control periods"):
        EnergeticSwarmEnv(window=0.03)
    with pytest.raises(ValueError, match="kp must be"):
        EnergeticSwarmEnv(kp=-1.0)
    with pytest.raises(ValueError, match="safety must be"):
        EnergeticSwarmEnv(safety="on")
    with pytest.raises(ValueError, match="camera must be one of"):
        EnergeticSwarmEnv(camera="drone")


def test_observation_is_the_state_the_next_tick_acts_on():
    env = gymnasium.make("EnergeticSwarm-v0")
    try:
        base = env.unwrapped
        env.reset(seed=2)
        kinds = set()
        for _ in range(8):
            env.step(np.zeros(4, np.float32))
            loop = base.loop
            # robots' state when the next tick starts a window, else the model's members
            source = loop.robot_state.position if loop.window_starts else loop.sim.x
            assert np.array_equal(base._x, source)
            kinds.add(loop.window_starts)
        assert kinds == {True, False}
    finally:
        env.close()


def test_every_episode_steps_like_one_in_a_new_env():
    env = EnergeticSwarmEnv()
    fresh = EnergeticSwarmEnv()
    try:
        env.reset(seed=4)
        _steps(env, 25)
        env.reset(seed=4)  # after steps: a new world
        again = _steps(env, 40)
        fresh.reset(seed=4)
        first = _steps(fresh, 40)
        for a, b in zip(first, again, strict=True):
            assert np.array_equal(a[0], b[0]) and a[1:] == b[1:]
    finally:
        env.close()
        fresh.close()


def test_a_restarted_world_steps_like_a_new_one():
    from swarm_env.robots.world import RobotWorld

    x = np.array([[2.0 * i, 0.3 * i] for i in range(6)])
    heading, speed = np.linspace(0, 1, 6), np.full(6, 3.0)

    def drive(world):
        world.reset(x, heading, speeds=speed)
        for k in range(120):
            world.set_wheel_speeds(np.full(6, 20.0 + k % 7), np.full(6, 25.0))
            world.step(1)
        return world.measure().position

    with RobotWorld(6) as used, RobotWorld(6) as new:
        drive(used)
        used.restart()
        assert np.array_equal(drive(used), drive(new))


def test_deepcopy_has_its_own_world_and_steps_like_the_original():
    env = EnergeticSwarmEnv()
    try:
        env.reset(seed=5)
        _steps(env, 20)
        twin = copy.deepcopy(env)
        try:
            assert twin.client_id != env.client_id
            before = env.loop.robot_state.position.copy()
            ahead = _steps(twin, 30, seed=100)
            # stepping the copy does not move the original's robots
            assert np.array_equal(env.loop.robot_state.position, before)
            same = _steps(env, 30, seed=100)
            for a, b in zip(ahead, same, strict=True):
                assert np.array_equal(a[0], b[0]) and a[1:] == b[1:]
        finally:
            twin.close()
    finally:
        env.close()


def test_pickle_round_trip_steps_exactly_like_the_original():
    env = gymnasium.make("EnergeticSwarm-v0", window=0.05)
    try:
        env.reset(seed=6)
        _steps(env, 15)
        thawed = pickle.loads(pickle.dumps(env))
        try:
            assert thawed.unwrapped.client_id != env.unwrapped.client_id
            for a, b in zip(_steps(env, 30, 7), _steps(thawed, 30, 7), strict=True):
                assert np.array_equal(a[0], b[0]) and a[1:] == b[1:]
        finally:
            thawed.close()
    finally:
        env.close()


def test_closed_env_pickles_and_resets():
    env = EnergeticSwarmEnv()
    env.close()
    thawed = pickle.loads(pickle.dumps(env))
    obs, _ = thawed.reset(seed=0)
    assert np.isfinite(obs).all()
    thawed.close()


def test_expert_keeps_robots_apart_and_tracking_honest_for_two_seconds():
    env = gymnasium.make("EnergeticSwarm-v0")
    expert = swarm_env.ExpertPolicy(env)
    try:
        obs, _ = env.reset(seed=3)
        closest, track = np.inf, []
        for _ in range(120):
            action, _ = expert.predict(obs)
            obs, _, terminated, _, info = env.step(action)
            assert not terminated and not info["robot_collision"]
            closest = min(closest, info["robot_min_distance"])
            track.append(info["robot_tracking_error"])
        assert closest > 0.5
        assert 0.0 < max(track) < 0.05
    finally:
        env.close()


def test_human_mode_without_a_display_is_a_clear_error_not_a_crash(monkeypatch):
    # DISPLAY removed: the env must say so even where a display exists (CI's Xvfb)
    from swarm_env.errors import DisplayUnavailableError

    monkeypatch.delenv("DISPLAY", raising=False)
    env = EnergeticSwarmEnv(render_mode="human")
    with pytest.raises(DisplayUnavailableError, match="xvfb-run"):
        env.reset(seed=0)
    env.close()
