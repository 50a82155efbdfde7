"""The paper's second run (Figs. 3-4) on PyBullet robots: targets, allocation, video, CLI."""

import json

import imageio.v3 as iio
import numpy as np
import pytest

from swarm_env.allocation import DEFAULT_TOL
from swarm_env.cli import main
from swarm_env.robots.two_loop import TwoLoopConfig
from swarm_env.scenarios.wmr_circle import WmrConfig
from swarm_env.studies.wmr_circle import run_wmr_circle

WMR_KEYS = {
    "center_rmse_steady",
    "max_abs_u_transient",
    "max_abs_u_steady",
    "allocation_infeasible_steps",
    "allocation_overridden_steps",
    "allocation_status_counts",
    "max_allocation_residual",
    "robot_tracking_rmse",
    "robot_tracking_max",
    "min_robot_distance",
    "robot_collisions",
    "wheel_saturation_steps",
    "video",
    "temperature_steady_error",
    "potential_steady_error",
    "model_temperature_steady_error",
    "steps",
    "sim_time_s",
    "wall_time_s",
}


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("wmr")
    return run_wmr_circle(WmrConfig(), out, video=None), out


def test_wmr_circle_meets_the_targets_on_the_robots(full_run):
    result, _ = full_run
    m = result.metrics
    cfg = WmrConfig()
    assert m["steps"] == 1800 and m["error"] is None
    assert m["temperature_steady_error"] <= 0.25 * cfg.temperature_target
    assert m["potential_steady_error"] <= 0.1 * cfg.potential_target
    assert m["center_rmse_steady"] <= 0.05
    assert 0.0 < m["robot_tracking_rmse"] <= 0.02
    assert m["robot_collisions"] == 0 and m["min_robot_distance"] > m["collision_distance"]


def test_allocation_residual_and_status_agree_at_every_step(full_run):
    # What the allocation reports must be what it did: a step counts as feasible exactly
    # when B u = nu holds to the tolerance, and the run's counts are those steps.
    result, _ = full_run
    s, m = result.series, result.metrics
    tol = DEFAULT_TOL * np.maximum(1.0, np.abs(s["nu"]).max(axis=1))
    missed = s["allocation_error"] > tol  # max|B u - nu| of the force the model applied
    assert np.array_equal(missed, ~s["feasible"])
    np.testing.assert_allclose(s["allocation_error"], s["residual"], rtol=1e-6, atol=1e-12)
    status = s["status"].astype(str)
    unmet = np.isin(status, ["infeasible", "overridden", "solver_inaccurate"])
    assert np.array_equal(missed, unmet)
    assert m["allocation_infeasible_steps"] == int(missed.sum())
    assert m["allocation_overridden_steps"] == int(np.sum(status == "overridden"))
    # steps that miss B u = nu give way to the robots' limits, not the bounds: after the
    # transient they are "overridden" (the rows won), and the rows always held
    steady = s["t"] >= 5.0
    assert not np.any(status[steady] == "infeasible")
    assert m["allocation_overridden_steps"] > 0
    # (to the solvers' row tolerance, 1e-9 of the largest limit: m/s^2 of normalised rows)
    assert m["max_inequality_violation"] <= 1e-8


def test_wmr_circle_writes_metrics_and_plots(full_run):
    _, out = full_run
    data = json.loads((out / "metrics.json").read_text())
    assert WMR_KEYS <= set(data)
    assert data["video"] is None
    for name in ("inputs.png", "paths.png", "outputs.png"):
        assert (out / name).stat().st_size > 10_000
    series = np.load(out / "series.npz")
    assert series["robot_xy"].shape == (1800, 6, 2)
    assert series["tracking_errors"].shape == (1800, 4, 6)
    collide = series["min_robot_distance"] < data["collision_distance"]
    assert data["robot_collisions"] == int(np.sum(collide))


def test_plain_allocation_is_selectable_and_differs(full_run):
    safe, _ = full_run
    plain = run_wmr_circle(WmrConfig(safety=None, duration=4.0), None, video=None)
    assert plain.metrics["safety_steps"] == 0 and safe.metrics["safety_steps"] > 0
    assert plain.metrics["config"]["safety"] is None


def test_same_seed_same_metrics():
    a = run_wmr_circle(WmrConfig(duration=3.0, seed=2), None, video=None).metrics
    b = run_wmr_circle(WmrConfig(duration=3.0, seed=2), None, video=None).metrics
    c = run_wmr_circle(WmrConfig(duration=3.0, seed=3), None, video=None).metrics
    timing = {"wall_time_s", "realtime_factor"}
    assert {k: v for k, v in a.items() if k not in timing} == {
        k: v for k, v in b.items() if k not in timing
    }
    assert a["temperature_final"] != c["temperature_final"]


@pytest.mark.parametrize(("fmt", "camera"), [("mp4", "follow"), ("gif", "overview")])
def test_video_decodes_with_expected_frames(tmp_path, fmt, camera):
    result = run_wmr_circle(
        WmrConfig(duration=2.0), tmp_path, video=fmt, width=160, height=120, fps=10,
        camera=camera,
    )  # fmt: skip
    path = tmp_path / f"wmr-circle.{fmt}"
    assert result.metrics["video"] == str(path) and result.metrics["camera"] == camera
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
    with pytest.raises(ValueError, match="camera must be one of"):
        run_wmr_circle(WmrConfig(duration=1.0), None, video=None, camera="drone")


def test_cli_run_wmr_circle_options(tmp_path, capsys):
    code = main(["run", "wmr-circle", "--out", str(tmp_path), "--duration", "1", "--no-video",
                 "--quiet", "--window", "0.05", "--kp", "20", "--kd", "9", "--allocation",
                 "plain"])  # fmt: skip
    assert code == 0
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert data["steps"] == 60 and data["video"] is None
    loop = data["config"]["loop"]
    assert (loop["window"], loop["kp"], loop["kd"]) == (0.05, 20.0, 9.0)
    assert data["config"]["safety"] is None
    assert "center_rmse_steady" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--window", "0.03"], "whole number of control periods"),
        (["--kp", "0"], "argument --kp"),
        (["--kd", "-2"], "argument --kd"),
        (["--tracker-hz", "90"], "tracker_hz=90"),
    ],
)
def test_cli_rejects_bad_loop_options(tmp_path, capsys, args, message):
    argv = ["run", "wmr-circle", "--out", str(tmp_path), "--duration", "1", "--no-video",
            "--quiet", *args]  # fmt: skip
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse rejects non-positive numbers itself
        code = exc.code
    assert code == 2
    assert message in capsys.readouterr().err
