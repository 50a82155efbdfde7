"""Faults of the robots: validation, off = unchanged, seeds, failure, delay, the study."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pybullet as p
import pytest

import swarm_env.robots.two_loop as two_loop_module
from swarm_env.cli import main
from swarm_env.core.obstacles import obstacle_rows
from swarm_env.core.safety import SafetyConfig
from swarm_env.envs.robot_env import EnergeticSwarmEnv
from swarm_env.errors import InvalidValueError
from swarm_env.robots.faults import (
    RANDOMIZE,
    DelayLine,
    FaultConfig,
    fault_rng,
    noise_margin,
    parse_failure,
)
from swarm_env.scenarios.wmr_circle import WmrConfig, build_two_loop
from swarm_env.studies.robustness import run_robustness
from swarm_env.studies.wmr_circle import run_wmr_circle

#: Every fault option at its "off" value.
OFF = {
    "sensor_noise": 0.0, "actuation_delay": 0, "friction_range": (1.0, 1.0),
    "mass_range": "1,1", "robot_failure": [], "domain_randomization": False,
}  # fmt: skip
TIMING = ("wall_time_s", "realtime_factor")


def _run(seed=3, duration=0.5, **settings):
    config = WmrConfig(seed=seed, duration=duration).with_settings(**settings)
    return run_wmr_circle(config, None, video=None)


def _same(a, b):
    keys = set(a.series) | set(b.series)
    return all(np.array_equal(a.series[k], b.series[k]) for k in keys)


# ------------------------------------------------------------------ validation
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"sensor_noise": -0.01}, "sensor_noise must be a finite number >= 0"),
        ({"sensor_noise": float("nan")}, "sensor_noise must be"),
        ({"actuation_delay": -1}, r"actuation_delay must be an integer in \[0, 240\]"),
        ({"actuation_delay": 1.5}, "actuation_delay must be an integer"),
        ({"friction_range": (1.3, 0.7)}, "friction_range must satisfy 0 < LO <= HI"),
        ({"mass_range": (0.0, 1.0)}, "mass_range must satisfy 0 < LO <= HI"),
        ({"mass_range": "1.2"}, "mass_range must be a pair LO,HI"),
        ({"failures": "2x10"}, "a failure must look like I@T"),
        ({"failures": "-1@10"}, "failure robot index must be an integer >= 0"),
        ({"failures": "1@0"}, "failure time must be a finite number > 0"),
        ({"failures": ["1@5", "1@6"]}, "a robot can fail once only"),
        ({"randomize": "yes"}, "randomize must be True or False"),
    ],
)
def test_fault_values_are_checked_and_named(kwargs, match):
    with pytest.raises(InvalidValueError, match=match):
        FaultConfig(**kwargs)


@pytest.mark.parametrize(
    ("settings", "match"),
    [
        ({"robot_failure": "6@10"}, r"robot index 6 out of range; the run has 6 robots"),
        ({"robot_failure": "1@30"}, r"time 30 s is outside the episode"),
        ({"robot_failure": ["0@1", "1@2", "2@3", "3@4", "4@5"]}, "fewer than 2 of 6 robots"),
        ({"friction_range": "0.9,0.8"}, "0 < LO <= HI"),
    ],
)
def test_failures_are_checked_against_the_run(settings, match):
    with pytest.raises(InvalidValueError, match=match):
        WmrConfig(duration=30.0).with_settings(**settings)


def test_failures_parse_from_every_form():
    assert parse_failure("2@10") == (2, 10.0)
    assert FaultConfig(failures=["3@7.5", (1, 2.0)]).failures == ((1, 2.0), (3, 7.5))
    assert FaultConfig(failures=(4, 1.0)).failures == ((4, 1.0),)
    assert WmrConfig().with_settings(robot_failure=[[0, 9.0]]).faults.failures == ((0, 9.0),)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--sensor-noise", "-1"], "argument --sensor-noise: expected a finite number >= 0"),
        (["--actuation-delay", "-2"], "argument --actuation-delay"),
        (["--friction-range", "1.3,0.7"], "friction_range must satisfy 0 < LO <= HI"),
        (["--mass-range", "a,b"], "mass_range must be a pair"),
        (["--fail", "6@10"], "robot index 6 out of range"),
        (["--fail", "1@40"], "time 40 s is outside the episode"),
    ],
)
def test_cli_refuses_bad_fault_values_with_status_2(tmp_path, capsys, args, message):
    argv = ["run", "wmr-circle", "--out", str(tmp_path), "--no-video", "--quiet", *args]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse refuses a negative sigma itself
        code = exc.code
    assert code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "metrics.json").exists()


def test_cli_refuses_faults_where_the_scenario_has_no_robots(tmp_path, capsys):
    assert main(["run", "regulation", "--out", str(tmp_path), "--fail", "1@5"]) == 2
    assert "--fail apply to wmr-circle only" in capsys.readouterr().err
    argv = ["seeds", "point-mass", "--seeds", "0", "--out", str(tmp_path), "--sensor-noise", "0.01"]
    assert main(argv) == 2
    assert "faults of the robots" in capsys.readouterr().err


def test_env_takes_the_faults_and_refuses_a_failure():
    env = EnergeticSwarmEnv(sensor_noise=0.01, actuation_delay=2, mass_range=(0.9, 1.1))
    faults = env.config.faults
    assert (faults.sensor_noise, faults.actuation_delay, faults.mass_range) == (0.01, 2, (0.9, 1.1))
    env.close()
    with pytest.raises(InvalidValueError, match="robot_failure='1@10': a failure changes"):
        EnergeticSwarmEnv(robot_failure="1@10")
    with pytest.raises(InvalidValueError, match="sensor_noise must be"):
        EnergeticSwarmEnv(sensor_noise=-1.0)


# ------------------------------------------------------------------ off and seeds
def test_every_fault_off_is_the_run_without_faults_bit_for_bit():
    plain, off = _run(), _run(**OFF)
    assert _same(plain, off)
    drop = ("config", "faults", "running_robots", *TIMING)
    assert {k: v for k, v in plain.metrics.items() if k not in drop} == {
        k: v for k, v in off.metrics.items() if k not in drop
    }
    assert "faults" not in plain.metrics and off.metrics["faults"]["friction"] is None


def test_faults_are_reproducible_and_have_their_own_stream():
    noisy = _run(sensor_noise=0.02, friction_range=(0.7, 1.3))
    again = _run(sensor_noise=0.02, friction_range=(0.7, 1.3))
    other = _run(sensor_noise=0.02, friction_range=(0.7, 1.3), fault_seed=5)
    plain = _run()
    assert _same(noisy, again) and noisy.metrics["faults"] == again.metrics["faults"]
    assert not np.array_equal(noisy.series["robot_xy"], other.series["robot_xy"])
    assert noisy.metrics["faults"]["friction"] != other.metrics["faults"]["friction"]
    # the start placement is drawn from the run's seed alone
    for run in (noisy, other):
        assert np.array_equal(run.series["robot_xy"][0], plain.series["robot_xy"][0])
    # each component has its own sub-stream: the friction factors do not depend on the noise
    friction_only = _run(friction_range=(0.7, 1.3))
    assert friction_only.metrics["faults"]["friction"] == noisy.metrics["faults"]["friction"]


def test_randomize_draws_the_preset_per_episode():
    config = FaultConfig(randomize=True)
    rng = fault_rng(0)
    first, second = config.draw(6, rng), config.draw(6, rng)
    for ep in (first, second):
        assert 0.0 <= ep.sensor_noise <= RANDOMIZE.sensor_noise
        assert ep.actuation_delay in (0, 1, 2)
        assert np.all((ep.friction >= 0.7) & (ep.friction <= 1.3))
        assert np.all((ep.mass >= 0.8) & (ep.mass <= 1.2))
        assert ep.failures == ()
    assert not np.array_equal(first.friction, second.friction)
    explicit = FaultConfig(randomize=True, sensor_noise=0.05).draw(6, fault_rng(0))
    assert explicit.sensor_noise == 0.05 and np.array_equal(explicit.mass, first.mass)


def test_env_faults_follow_the_episode_seed():
    env = EnergeticSwarmEnv(sensor_noise=0.02, domain_randomization=True)
    plain = EnergeticSwarmEnv()
    try:
        obs, _ = env.reset(seed=4)
        masses = env.loop.episode.mass.copy()
        again, _ = env.reset(seed=4)
        assert np.array_equal(obs, again) and np.array_equal(env.loop.episode.mass, masses)
        env.reset()  # the stream goes on: another episode, other factors
        assert not np.array_equal(env.loop.episode.mass, masses)
        clean, _ = plain.reset(seed=4)
        env.reset(seed=4)
        assert np.array_equal(env.loop.true_state.position, plain.loop.true_state.position)
        assert not np.array_equal(obs, clean)  # the observation holds what the sensors report
    finally:
        env.close()
        plain.close()


# ------------------------------------------------------------------ noise margin
def test_the_barrier_is_widened_by_the_noise_margin():
    config = WmrConfig(seed=0, duration=1.0).with_settings(sensor_noise=0.02)
    loop = build_two_loop(config)
    try:
        loop.reset(*config.initial_state(np.random.default_rng(0)))
        assert loop.sim.safety.distance == pytest.approx(0.6 + 3 * np.sqrt(2) * 0.02)
        assert noise_margin(0.02) == pytest.approx(0.0849, abs=1e-4)
        # the start placement keeps the undisturbed barrier
        assert config.initial_state(np.random.default_rng(0))[0] == pytest.approx(
            WmrConfig(seed=0).initial_state(np.random.default_rng(0))[0]
        )
    finally:
        loop.world.close()


# ------------------------------------------------------------------ failure
def test_a_failed_robot_stops_with_its_motors_off_and_the_swarm_goes_on():
    config = WmrConfig(seed=2, duration=3.0).with_settings(robot_failure="2@0.5")
    loop = build_two_loop(config)
    world = loop.world
    try:
        loop.reset(*config.initial_state(np.random.default_rng(config.seed)))
        ticks = [loop.tick() for _ in range(60)]  # 1 s
        assert world.halted == (2,)
        assert list(loop.active) == [0, 1, 3, 4, 5]
        assert loop.sim.model.num_members == 5
        assert loop.sim.reference.sample(1.0).potential == pytest.approx(30 * (5 / 6) ** 2)
        assert loop.sim.obstacles.shape == (1, 2)
        after = [t for t in ticks if t.t >= 0.5]
        assert all(t.active is not None and 2 not in t.active for t in after)
        stopped = after[0].robots.position[2]
        for t in after:
            assert np.linalg.norm(t.robots_next.position[2] - stopped) < 1e-3
            assert np.isnan(t.tracking_errors[:, 2]).all()
            assert np.isfinite(t.tracking_errors[:, loop.active]).all()
        moving = np.linalg.norm(after[-1].robots_next.velocity[loop.active], axis=1)
        assert np.all(moving > 1.0)  # the others still run
        # motors off: pushed, the failed robot rolls on freely (a motor held at zero speed
        # would brake it to rest within 0.15 s), and drive() does not wake its motors
        heading = world.measure().heading[2]
        push = (np.cos(heading), np.sin(heading), 0.0)
        p.resetBaseVelocity(world.body_ids[2], push, (0, 0, 0), physicsClientId=world.client_id)
        for _ in range(60):
            world.drive(np.full(6, 50.0), np.full(6, 50.0))
            world.step(1)
        speed = np.linalg.norm(world.measure().velocity[2])
        assert 0.5 < speed < 1.0
    finally:
        world.close()


@pytest.mark.slow
def test_no_collision_when_the_swarm_passes_a_failed_robot():
    # seed 104: robot 2 fails at 2 s and a lap later the swarm sweeps past it, one robot
    # within 2.5 m; the lane (half-width 2.03 m at 5 m/s) steers the passing members
    # aside, so they stay well clear of the point's own 0.6 m barrier (1.27 m before the
    # lanes, held off by that barrier alone)
    run = _run(seed=104, duration=9.0, robot_failure="2@2")
    m = run.metrics
    assert m["running_robots"] == 5 and m["robot_collisions"] == 0
    xy = run.series["robot_xy"]
    others = [0, 1, 3, 4, 5]
    gap = np.linalg.norm(xy[:, others] - xy[-1, 2], axis=2)[run.series["t"] > 2.5]
    assert 1.0 < gap.min() < 2.5
    assert m["potential_target"] == pytest.approx(30 * (5 / 6) ** 2)


def test_obstacle_rows_are_the_barrier_of_a_fixed_point():
    rng = np.random.default_rng(1)
    cfg = SafetyConfig(distance=0.6, rate=3.0, approach_rate=8.0)
    x = np.array([[1.0, 0.2], [4.0, 4.0]])
    v = np.array([[-3.0, 0.5], [1.0, 0.0]])
    a0 = rng.normal(size=(2, 2))
    gain = np.array([0.5, 0.5])
    lo, hi = np.full(4, -25.0), np.full(4, 25.0)
    G, h = obstacle_rows(x, v, a0, gain, np.zeros((1, 2)), cfg, lo, hi)
    G = G.toarray()
    assert G.shape == (1, 4) and not G[:, 2:].any()  # the far member has no row
    for _ in range(3):
        u = rng.normal(size=4) * 10
        a = a0[0] + gain[0] * u[:2]
        dx = x[0]
        b, db, ddb = dx @ dx - 0.36, 2 * dx @ v[0], 2 * v[0] @ v[0] + 2 * dx @ a
        cbf = ddb + 11.0 * db + 24.0 * b
        assert h[0] - G[0] @ u == pytest.approx(cbf / (2 * np.linalg.norm(dx)))
    assert obstacle_rows(x, v, a0, gain, np.zeros((0, 2)), cfg, lo, hi) is None


# ------------------------------------------------------------------ delay
def test_delay_line_gives_each_command_k_steps_later():
    line = DelayLine(2, np.zeros(1), np.ones(1))
    out = [line.push(np.array([float(k)]), np.array([-float(k)])) for k in range(1, 6)]
    assert [o[0][0] for o in out] == [0.0, 0.0, 1.0, 2.0, 3.0]
    assert out[0][1][0] == 1.0 and out[4][1][0] == -3.0


def test_the_loop_applies_each_wheel_command_k_physics_steps_late(monkeypatch):
    k = 3
    config = WmrConfig(seed=1, duration=1.0).with_settings(actuation_delay=k)
    loop = build_two_loop(config)
    commanded, applied = [], []
    real_command, real_drive = two_loop_module.wheel_command, loop.world.drive

    def command(*args):
        out = real_command(*args)
        commanded.append(out.left.copy())
        return out

    def drive(left, right):
        applied.append(np.array(left, copy=True))
        real_drive(left, right)

    monkeypatch.setattr(two_loop_module, "wheel_command", command)
    try:
        x, v = config.initial_state(np.random.default_rng(1))
        loop.reset(x, v)
        monkeypatch.setattr(loop.world, "drive", drive)
        for _ in range(5):
            loop.tick()
        assert len(applied) == len(commanded) == 20  # one per physics step at 240 Hz
        start = np.linalg.norm(v, axis=1) / loop.world.robot.wheel_radius
        for step in range(k):
            assert np.array_equal(applied[step], start)
        for step in range(k, 20):
            assert np.array_equal(applied[step], commanded[step - k])
    finally:
        loop.world.close()


# ------------------------------------------------------------------ study
@pytest.mark.slow
def test_robustness_quick_runs_end_to_end_and_resumes(tmp_path, capsys):
    study = run_robustness(tmp_path, [0], quick=True, workers=1, progress=False)
    assert study.report.ok and len(study.report.done) == 6  # the shared "off" run once
    for name in ("robustness.csv", "summary.json", "summary.md"):
        assert (tmp_path / name).exists()
    for fault in ("sensor_noise", "actuation_delay", "friction", "mass", "failure"):
        assert (tmp_path / f"robustness-{fault}.png").exists()
    summary = json.loads((tmp_path / "summary.json").read_text())
    failure = summary["faults"]["failure"]["levels"]
    assert [e["level"] for e in failure] == [0, 1]
    assert len((tmp_path / "robustness.csv").read_text().splitlines()) == 1 + 10
    code = main(["robustness", "--quick", "--out", str(tmp_path), "--workers", "1", "--quiet"])
    assert code == 0
    assert "0 runs done, 6 loaded" in capsys.readouterr().out


def test_robustness_refuses_unknown_faults_and_a_run_without_its_failure(tmp_path):
    with pytest.raises(TypeError, match="unknown robustness fault option"):
        run_robustness(tmp_path, [0], faults=["wind"])
    with pytest.raises(InvalidValueError, match="does not contain the failure"):
        run_robustness(tmp_path, [0], faults=["failure"], duration=5.0)
    assert dataclasses.replace(FaultConfig(), sensor_noise=0.0).active is False


# ------------------------------------------------------------------ lanes
def _line_lane(speed=5.0):
    """A straight reference center at ``speed`` along x: the lane of a point is the fixed
    ray behind it (``o - V s``), sampled as the simulation samples it."""
    from swarm_env.core.obstacles import CenterAhead

    V = np.array([speed, 0.0])
    ahead = CenterAhead(lambda t: (V * t, V, np.zeros(2)), 1 / 60)
    return V, ahead


def test_lane_row_is_the_barrier_of_the_distance_to_the_lane():
    from swarm_env.core.obstacles import LANE_MARGIN, LANE_RATES, lane_rows, pass_distance

    V, ahead = _line_lane()
    rng = np.random.default_rng(4)
    cfg = SafetyConfig(distance=0.6, rate=3.0, approach_rate=8.0)
    o = np.array([[10.0, 0.0]])  # the obstacle 10 m ahead of the line's start
    # member 0 beside the lane 6 m behind the point (it would pass it in 1.2 s), moving
    # with the lane and towards it; member 1 beyond the lane's horizon ahead
    x = np.array([[4.0, 1.5], [-60.0, 0.3]])
    v = np.array([V + [0.0, -0.4], V])
    a0 = rng.normal(size=(2, 2))
    gain = np.array([0.5, 0.5])
    lo, hi = np.full(4, -25.0), np.full(4, 25.0)
    G, h = lane_rows(x, v, a0, gain, o, ahead.offsets(0.0), ahead.times, V, np.zeros(2), cfg,
                     1.0, lo, hi)  # fmt: skip
    G = G.toarray()
    assert G.shape == (1, 4) and not G[:, 2:].any()  # no lane beyond the horizon
    a1, a2 = LANE_RATES
    width = pass_distance(5.0, cfg) + LANE_MARGIN  # the lane moves at the swarm's 5 m/s
    for _ in range(3):
        u = rng.normal(size=4) * 10
        a = a0[0] + gain[0] * u[:2]
        d, dv, da = x[0, 1], v[0, 1], a[1]  # the distance to the lane is |y|
        b, db, ddb = d * d - width**2, 2 * d * dv, 2 * dv * dv + 2 * d * da
        cbf = ddb + (a1 + a2) * db + a1 * a2 * b
        assert h[0] - G[0] @ u == pytest.approx(cbf / (2 * abs(d)), rel=1e-6)
    # half open: the row keeps half the width
    G2, h2 = lane_rows(x, v, a0, gain, o, ahead.offsets(0.0), ahead.times, V, np.zeros(2), cfg,
                       0.5, lo, hi)  # fmt: skip
    shift = 0.5 * a1 * a2 * (width**2 - (0.5 * width) ** 2) / abs(x[0, 1])
    assert h2[0] - h[0] == pytest.approx(shift)


def test_center_ahead_samples_the_signal_once_per_tick():
    from swarm_env.core.obstacles import LANE_HORIZON, CenterAhead
    from swarm_env.core.references import Circle

    calls = []
    circle = Circle()

    def signal(t):
        calls.append(t)
        return circle(t)

    ahead = CenterAhead(signal, 1 / 60)
    assert ahead.times[-1] == pytest.approx(LANE_HORIZON, abs=1 / 60)
    for k in range(200):
        t = k / 60
        off = ahead.offsets(t)
        if k in (0, 77, 199):
            want = np.array([circle(t + s)[0] for s in ahead.times]) - circle(t)[0]
            assert np.allclose(off, want, atol=1e-12)
    # one center sample per tick and one for c(t) itself, with a refill per horizon
    assert len(calls) < 200 * 2 + 3 * ahead.count


def test_handover_starts_where_it_is_told_and_joins_the_base():
    from swarm_env.core.references import Circle, Handover

    base = Circle()
    h = Handover(base, 10.0, (1.0, 2.0), (0.5, -1.0), tau=1.0)
    value, rate, _ = h(10.0)
    assert np.allclose(value, [1.0, 2.0]) and np.allclose(rate, [0.5, -1.0])
    assert np.allclose(h(9.0)[0], base(9.0)[0])  # before the start: the base
    eps = 1e-5
    for t in (10.2, 11.5, 14.0):  # derivatives by central differences
        v, d, dd = h(t)
        assert np.allclose((h(t + eps)[0] - h(t - eps)[0]) / (2 * eps), d, atol=1e-7)
        assert np.allclose((h(t + eps)[1] - h(t - eps)[1]) / (2 * eps), dd, atol=1e-7)
    assert np.linalg.norm(h(25.0)[0] - base(25.0)[0]) < 1e-4


def test_a_failure_hands_the_center_over_and_opens_lanes():
    config = WmrConfig(seed=104, duration=3.0).with_settings(robot_failure="2@1")
    x0, v0 = config.initial_state(np.random.default_rng(config.seed))
    loop = build_two_loop(config)
    try:
        loop.reset(x0, v0)
        while loop.sim.t < 1.0 + 1e-9:
            loop.tick()
        sim, state = loop.sim, loop.robot_state
        assert sim.obstacles.shape == (1, 2)
        now = sim.model.evaluate(state.position[loop.active], state.velocity[loop.active])
        ref = sim.reference.center(1.0 + 1 / 60)
        # the reference starts from the running robots' center, not the old swarm's
        assert np.linalg.norm(ref[0] - now.outputs.center) < 0.2
        assert np.linalg.norm(ref[0] - config.reference.center(1.0 + 1 / 60)[0]) > 0.01
        while loop.sim.t < 3.0:
            loop.tick()
        assert sim._ahead is not None  # the lanes were built
    finally:
        loop.world.close()


def test_pass_distance_is_where_the_point_barrier_stops_braking():
    from swarm_env.core.obstacles import pass_distance

    cfg = SafetyConfig(distance=0.6, rate=3.0, approach_rate=8.0)
    a1, a2, D, s = 8.0, 3.0, 0.6, 5.0
    d = pass_distance(s, cfg)
    assert d == pytest.approx(1.8784, abs=1e-4)
    to_go = np.linspace(0.0, 20.0, 20001)  # distance left to the closest approach

    def least(miss):  # the barrier's left side with no acceleration, over the pass
        r2 = to_go**2 + miss**2
        return np.min(2 * s * s - 2 * (a1 + a2) * s * to_go + a1 * a2 * (r2 - D * D))

    assert least(d + 1e-3) > 0 > least(d - 1e-3)


def test_the_outputs_plot_draws_the_retargeted_potential():
    """After a failure J_des is the remaining members' share: outputs.png draws it per tick
    (the run's own target before), and the robots' T and J beside it."""
    from swarm_env.studies.wmr_circle import robot_outputs

    config = WmrConfig(seed=0)
    t = np.arange(4) / 60.0
    series = {
        "t": t,
        "temperature": np.zeros(4),
        "potential": np.zeros(4),
        "robot_temperature": np.array([1.0, 1.1, 1.2, 1.3]),
        "robot_potential": np.array([29.0, 30.0, 21.0, 20.0]),
    }
    plain = robot_outputs(series, config)
    assert np.array_equal(plain["potential_ref"], np.full(4, config.potential_target))
    assert np.array_equal(plain["temperature"], series["robot_temperature"])
    assert np.array_equal(plain["potential"], series["robot_potential"])
    target = np.array([30.0, 30.0, 30 * (5 / 6) ** 2, 30 * (5 / 6) ** 2])
    failed = robot_outputs({**series, "potential_target": target}, config)
    assert np.array_equal(failed["potential_ref"], target)
    assert np.array_equal(failed["temperature_ref"], np.ones(4) * config.temperature_target)
