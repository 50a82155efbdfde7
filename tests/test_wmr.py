"""The paper's second run (Figs. 3-4) on PyBullet robots: bounds, tracking, video, determinism."""

import json

import imageio.v3 as iio
import numpy as np
import pytest

from swarm_env.cli import main
from swarm_env.robots.two_loop import TwoLoopConfig
from swarm_env.scenarios.wmr_circle import WmrConfig
from swarm_env.studies.wmr_circle import run_wmr_circle

WMR_KEYS = {
    "center_rmse_steady",
    "max_abs_u_steady",
    "allocation_infeasible_steps",
    "robot_tracking_rmse",
    "robot_tracking_max",
    "min_robot_distance",
    "robot_collisions",
    "wheel_saturation_steps",
    "video",
    "temperature_steady_error",
    "potential_steady_error",
    "max_abs_u",
    "steps",
    "sim_time_s",
    "wall_time_s",
}


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("wmr")
    return run_wmr_circle(WmrConfig(), out, video=None), out


def test_wmr_circle_meets_the_paper_bounds_and_tracks(full_run):
    result, _ = full_run
    m, s = result.metrics, result.series
    cfg = WmrConfig()
    steady = s["t"] >= cfg.bounds.switch_time
    assert np.max(np.abs(s["u"])) <= 25.0 + 1e-9
    assert np.max(np.abs(s["u"][steady])) <= 17.0 + 1e-9
    assert m["max_abs_u_steady"] <= 17.0 + 1e-9
    assert m["allocation_infeasible_steps_steady"] == 0
    assert m["temperature_steady_error"] <= 0.25 * cfg.temperature_target
    assert m["potential_steady_error"] <= 0.05 * cfg.potential_target
    assert m["center_rmse_steady"] <= 0.1
    assert m["robot_tracking_rmse"] <= 0.01 and m["robot_tracking_max"] <= 0.05
    assert m["robot_collisions"] == 0 and m["min_robot_distance"] > m["collision_distance"]
    assert m["steps"] == 1800 and m["error"] is None


def test_wmr_circle_writes_metrics_and_plots(full_run):
    _, out = full_run
    data = json.loads((out / "metrics.json").read_text())
    assert WMR_KEYS <= set(data)
    assert data["video"] is None
    for name in ("inputs.png", "paths.png", "outputs.png"):
        assert (out / name).stat().st_size > 10_000
    series = np.load(out / "series.npz")
    assert series["robot_xy"].shape == (1800, 6, 2)
    collide = series["min_robot_distance"] < data["collision_distance"]
    assert data["robot_collisions"] == int(np.sum(collide))


def test_same_seed_same_metrics():
    a = run_wmr_circle(WmrConfig(duration=4.0, seed=2), None, video=None).metrics
    b = run_wmr_circle(WmrConfig(duration=4.0, seed=2), None, video=None).metrics
    c = run_wmr_circle(WmrConfig(duration=4.0, seed=3), None, video=None).metrics
    timing = {"wall_time_s", "realtime_factor"}
    assert {k: v for k, v in a.items() if k not in timing} == {
        k: v for k, v in b.items() if k not in timing
    }
    assert a["temperature_final"] != c["temperature_final"]


@pytest.mark.parametrize("fmt", ["mp4", "gif"])
def test_video_decodes_with_expected_frames(tmp_path, fmt):
    result = run_wmr_circle(
        WmrConfig(duration=2.0), tmp_path, video=fmt, width=160, height=120, fps=10
    )
    path = tmp_path / f"wmr-circle.{fmt}"
    assert result.metrics["video"] == str(path)
    frames = iio.imread(path)
    if fmt == "mp4":
        assert frames.shape == (20, 120, 160, 3)  # 2 s at 10 fps
    else:
        # Pillow merges identical consecutive GIF frames; the swarm moves, so none are
        assert frames.shape[0] == 20
    assert frames.std() > 5  # not blank
    diffs = [np.abs(frames[i + 1].astype(int) - frames[i]).mean() for i in range(len(frames) - 1)]
    assert min(diffs) > 0  # no two consecutive frames identical


def test_failed_run_keeps_what_it_finished(tmp_path, monkeypatch):
    from swarm_env.robots.two_loop import TwoLoop

    original = TwoLoop.tick
    calls = {"n": 0}

    def flaky(self, nu=None):
        calls["n"] += 1
        if calls["n"] > 30:
            raise FloatingPointError("injected")
        return original(self, nu)

    monkeypatch.setattr(TwoLoop, "tick", flaky)
    with pytest.raises(RuntimeError, match="failed after 30 ticks"):
        run_wmr_circle(WmrConfig(duration=2.0), tmp_path, video="mp4", width=160, height=120)
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert data["steps"] == 30 and "injected" in data["error"]
    assert iio.imread(tmp_path / "wmr-circle.mp4").shape[0] >= 10  # frames so far kept


def test_bad_config_values_name_the_field():
    with pytest.raises(ValueError, match="control_hz=70 must divide physics_hz=240"):
        TwoLoopConfig(control_hz=70)
    with pytest.raises(ValueError, match="window=0.03 s must be a whole number of control periods"):
        TwoLoopConfig(window=0.03)
    with pytest.raises(ValueError, match="duration must be > 0"):
        WmrConfig(duration=0.0)
    with pytest.raises(ValueError, match="fps must be an integer in"):
        run_wmr_circle(WmrConfig(duration=1.0), None, video=None, fps=0)


def test_cli_run_wmr_circle_no_video(tmp_path, capsys):
    code = main(["run", "wmr-circle", "--out", str(tmp_path), "--duration", "1", "--no-video",
                 "--quiet"])
    assert code == 0
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert data["steps"] == 60 and data["video"] is None
    assert "center_rmse_steady" in capsys.readouterr().out
