"""The task per member (what --members M means everywhere) and the errors around it."""

from __future__ import annotations

import math
import warnings

import gymnasium
import numpy as np
import pytest

import swarm_env  # noqa: F401  (registers the envs)
from swarm_env.cli import main
from swarm_env.core.simulation import BoundSchedule
from swarm_env.errors import EnvelopeWarning, InvalidValueError
from swarm_env.scenarios.scaling import MemberScale
from swarm_env.scenarios.wmr_circle import WmrConfig


def test_six_members_are_the_papers_task_exactly():
    cfg = WmrConfig()
    assert MemberScale(6, 6).identity and cfg.potential_target == 30.0
    assert cfg.params.repulsion == 10.0 and cfg.params.attraction == 2.0
    assert cfg.start_radius == 3.0 and cfg.gains.potential_gain == 60.0


@pytest.mark.parametrize("m", [20, 100, 1000])
def test_each_member_keeps_its_room_forces_and_energy(m):
    cfg, base = WmrConfig(num_members=m), WmrConfig()
    # room: the mean squared distance from the center per unit area stays put
    assert cfg.potential_target / m**2 == pytest.approx(base.potential_target / 36)
    assert cfg.start_radius == pytest.approx(3.0 * math.sqrt(m / 6))
    # forces: each member's total pull B (M - 1) is the six-member swarm's
    assert cfg.params.attraction * (m - 1) == pytest.approx(2.0 * 5)
    # the free swarm's radius A / B grows with the room
    ratio = cfg.params.repulsion / cfg.params.attraction
    assert ratio == pytest.approx(5.0 * math.sqrt(m / 6))
    # energy per member, bounds and safety distance are kept
    assert cfg.temperature_target == 1.0 and cfg.bounds == base.bounds
    assert cfg.safety == base.safety
    # the potential's law keeps its reaching time: gain and layer scale with J_des
    k = cfg.potential_target / base.potential_target
    assert cfg.gains.potential_gain == pytest.approx(60.0 * k)
    assert cfg.gains.potential_layer == pytest.approx(5.0 * k)


def test_members_mean_the_same_task_in_run_and_both_envs():
    cfg = WmrConfig(num_members=20)
    assert WmrConfig().with_members(20).potential_target == cfg.potential_target
    pm = gymnasium.make("EnergeticSwarmPointMass-v0", num_members=20).unwrapped
    robots = gymnasium.make("EnergeticSwarm-v0", num_members=20).unwrapped
    for env in (pm, robots):
        assert env.num_members == 20
        assert env.task.potential_target == pytest.approx(cfg.potential_target)
        assert env.task.params.attraction == pytest.approx(cfg.params.attraction)
        assert env.arena_radius == pytest.approx(20.0 * math.sqrt(20 / 6))
    x_pm, _ = pm.task.initial_state(np.random.default_rng(3))
    x_run, _ = cfg.initial_state(np.random.default_rng(3))
    np.testing.assert_array_equal(x_pm, x_run)  # the same start draw
    robots.close()


def test_point_mass_env_tracks_at_fifty_members_with_safety():
    env = gymnasium.make("EnergeticSwarmPointMass-v0", num_members=50, safety=True,
                         action_mode="residual")  # fmt: skip
    obs, _ = env.reset(seed=0)
    for _ in range(120):
        obs, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
        assert not terminated and np.isfinite(obs).all()
    env.close()


def test_design_point_outside_the_envelope_is_announced():
    from swarm_env.studies.wmr_circle import run_wmr_circle

    cfg = WmrConfig(duration=0.2, bounds=BoundSchedule(25.0, 4.0, 0.1))
    env = cfg.envelope()
    assert env["outside_target"] and env["min_bound_target"] > 4.0
    with pytest.warns(EnvelopeWarning, match="outside the operational envelope"):
        result = run_wmr_circle(cfg, None, video=None)
    assert result.metrics["envelope"]["outside_target"]
    inside = WmrConfig(duration=0.2)
    assert not any(inside.envelope()[k] for k in ("outside_start", "outside_target"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", EnvelopeWarning)
        run_wmr_circle(inside, None, video=None)  # no warning inside the envelope


def test_zero_ticks_and_bad_options_are_one_line_errors(capsys, tmp_path):
    with pytest.raises(InvalidValueError, match="shorter than one control tick"):
        WmrConfig(duration=0.005)
    out = str(tmp_path / "o")
    assert main(["run", "wmr-circle", "--duration", "0.005", "--no-video", "--out", out]) == 2
    assert main(["run", "regulation", "--window", "0.1", "--kp", "5", "--out", out]) == 2
    err = capsys.readouterr().err
    assert "shorter than one control tick" in err and "--window, --kp apply to wmr-circle" in err
    assert main(["run", "wmr-circle", "--width", "-1", "--out", out]) == 2
    assert "--width must be" in capsys.readouterr().err


def test_a_start_too_crowded_is_refused_before_any_draw():
    from swarm_env.core.placement import initial_state

    with pytest.raises(InvalidValueError, match="radius of at least"):
        initial_state(1000, 2, np.random.default_rng(0), radius=5.0, min_distance=1.0)
