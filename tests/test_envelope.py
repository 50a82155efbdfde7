"""Operational envelope (paper II.C, eqs. 34-40): thresholds, fits, check, CLI."""

import csv
import json

import numpy as np
import pytest

from swarm_env.cli import main
from swarm_env.core.model import SwarmModel
from swarm_env.core.params import SwarmParams
from swarm_env.core.simulation import BoundSchedule, SwarmSimulation
from swarm_env.studies.envelope import (
    EnvelopeConfig,
    TrackingConfig,
    _exact_max,
    _LpCache,
    _pinv_run,
    _qp_window,
    _regulation_reference,
    check_design_point,
    conservative_bound,
    fit_linear,
    predict,
    regulation_point,
    run_envelope,
)

# Short runs: T and J settle within ~3 s with the study's gains; 0.4 s window.
SHORT = {"duration": 4.0, "steady_fraction": 0.1}
SHORT_ARGS = ["--duration", "4", "--steady-fraction", "0.1"]
TOL = 0.2
# Documented margin (docs/envelope.md): with an active bound the QP closed loop leaves
# the pinv trajectory, so the two thresholds differ by more than the bisection
# tolerance. Over the 36-point grid with 0.4 s windows the largest difference was
# 24 % of the exact value at one point and below 10 % at the others.
AGREEMENT_MARGIN = 0.15


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """A 2 x 2 grid over the paper's domain, run through the CLI."""
    out = tmp_path_factory.mktemp("envelope")
    args = ["envelope", "--out", str(out), "--grid", "2", "--tol", str(TOL), "--quiet"]
    assert main([*args, *SHORT_ARGS, "--workers", "2"]) == 0
    return out, json.loads((out / "envelope.json").read_text())


def test_outputs_written(sweep):
    out, data = sweep
    assert {"points", "fit", "bound", "paper", "config", "params", "gains"} <= set(data)
    assert set(data["fit"]) >= {"c0", "c1", "c2", "r2", "max_residual"}
    assert set(data["bound"]) >= {"c0", "c1", "c2"}
    assert data["paper"] == {"c0": 12.0, "c1": 1.45, "c2": -0.20}
    assert data["params"] == SwarmParams().to_dict()  # the robot swarm's defaults
    assert len(data["points"]) == 4
    for p in data["points"]:
        assert {"T", "J", "exact", "experimental", "diff", "settled", "reached"} <= set(p)
    rows = list(csv.DictReader((out / "envelope.csv").open()))
    assert len(rows) == 4 and float(rows[0]["exact"]) == pytest.approx(data["points"][0]["exact"])
    assert (out / "envelope.png").stat().st_size > 10_000
    assert len(list((out / "results").glob("reg_*.json"))) == 4


def test_every_point_settles(sweep):
    _, data = sweep
    for p in data["points"]:
        assert p["settled"] and p["reached"], p
        assert p["T_rel_error_max"] < 0.02 and p["J_rel_error_max"] < 0.02
    assert data["unsettled"] == [] and data["unreached"] == []


def test_exact_and_experimental_agree(sweep):
    _, data = sweep
    for p in data["points"]:
        assert abs(p["experimental"] - p["exact"]) <= TOL + AGREEMENT_MARGIN * p["exact"], p
        assert p["diff"] == pytest.approx(p["experimental"] - p["exact"])
    assert data["agreement"]["max_abs_diff"] == pytest.approx(
        max(abs(p["diff"]) for p in data["points"])
    )


def test_one_step_window_agrees_within_tolerance():
    # With a one-step window the QP trial starts from the pinv state and is judged on
    # that step alone, so bisection and LP must agree to the bisection tolerance.
    config = EnvelopeConfig(duration=4.0, steady_fraction=0.0025 / 4.0, tol=0.05)
    assert config.window_steps == 1
    for t_des, j_des in ((5.0, 5.0), (20.0, 20.0)):
        p = regulation_point(t_des, j_des, config)
        assert 0.0 <= p["experimental"] - p["exact"] <= config.tol


def test_signs_match_the_paper(sweep):
    _, data = sweep
    assert data["fit"]["c1"] > 0 and data["fit"]["c2"] < 0
    assert data["signs"]["matches_paper"]
    exact = {(p["T"], p["J"]): p["exact"] for p in data["points"]}
    for j in (5.0, 20.0):
        assert exact[(20.0, j)] > exact[(5.0, j)]  # grows with T
    for t in (5.0, 20.0):
        assert exact[(t, 5.0)] > exact[(t, 20.0)]  # falls with J


def test_conservative_bound_covers_every_point(sweep):
    _, data = sweep
    for p in data["points"]:
        plane = predict(data["bound"], np.array([p["T"], p["J"]]))[0]
        assert plane >= p["exact"] and plane >= p["experimental"]
    assert data["bound"]["c1"] == data["fit"]["c1"] and data["bound"]["shift"] >= 0


def test_resume_loads_every_point(sweep):
    out, data = sweep
    again = run_envelope(EnvelopeConfig(grid=2, tol=TOL, **SHORT), out, progress=False)
    assert again["timing"]["computed"] == 0 and again["timing"]["loaded"] == 4
    assert again["fit"] == data["fit"]


def test_fit_recovers_a_plane_and_bound_is_upper():
    rng = np.random.default_rng(1)
    x = rng.uniform(5, 20, size=(30, 2))
    y = 12.0 + 1.45 * x[:, 0] - 0.2 * x[:, 1]
    fit = fit_linear(x, y)
    assert fit["c0"] == pytest.approx(12.0) and fit["c1"] == pytest.approx(1.45)
    assert fit["c2"] == pytest.approx(-0.2) and fit["r2"] == pytest.approx(1.0)
    noisy = y + rng.normal(0, 1, 30)
    fit = fit_linear(x, noisy)
    bound = conservative_bound(fit, x, noisy)
    assert np.all(predict(bound, x) >= noisy)
    assert bound["shift"] == pytest.approx(np.max(noisy - predict(fit, x)), abs=1e-6)
    with pytest.raises(ValueError, match="at least 3 points"):
        fit_linear(x[:2], y[:2])


def test_pruned_maximum_is_the_true_maximum():
    # default window (3.6 s): its maximum is a near-collision spike, so pruning pays
    config = EnvelopeConfig()
    model = SwarmModel(config.params)
    run = _pinv_run(model, _regulation_reference(5.0, 5.0, 2), config)
    lp = _LpCache(run)
    pruned, _ = _exact_max(lp)
    brute = max(lp(j) for j in range(config.window_steps))
    assert pruned == brute
    # with samples already computed (as the sweep's quantile samples are) it prunes
    seeded = _LpCache(run)
    for j in range(0, config.window_steps, 4):
        seeded(j)
    before = len(seeded.values)
    assert _exact_max(seeded)[0] == brute
    assert before <= len(seeded.values) < config.window_steps / 2


def test_trial_from_snapshot_equals_full_run_with_bound_schedule():
    # The experimental protocol: unbounded transient, bound U in the window.
    config = EnvelopeConfig(duration=2.0, steady_fraction=0.25)
    model = SwarmModel(config.params)
    ref = _regulation_reference(12.0, 8.0, 2)
    run = _pinv_run(model, ref, config)
    x_w, v_w, t_w = run.snapshot
    u = 0.9 * float(run.window_umax.max())  # active somewhere in the window
    short = _qp_window(model, ref, config, run.snapshot, u, stop_at_infeasible=False)
    from swarm_env.core.sliding import SlidingController
    from swarm_env.studies.envelope import _initial

    full = SwarmSimulation(
        model,
        ref,
        controller=SlidingController(config.gains),
        dt=config.dt,
        allocation="qp",
        bounds=BoundSchedule(1e12, u, t_w),
    )
    full.reset(*_initial(config))
    infeasible = 0
    for i in range(config.steps):
        if i == config.window_start:
            assert np.array_equal(full.x, x_w) and np.array_equal(full.v, v_w)
        rec = full.step()
        infeasible += i >= config.window_start and not rec.allocation.feasible
    assert infeasible == short["infeasible_steps"]


@pytest.mark.slow
def test_tracking_fit_has_rate_terms_and_bounds_every_sample(tmp_path):
    args = ["envelope", "--tracking", "--out", str(tmp_path), "--grid", "2", "--quiet"]
    args += ["--duration", "6", "--steady-fraction", "0.5", "--workers", "2"]
    assert main(args) == 0
    data = json.loads((tmp_path / "tracking.json").read_text())
    assert set(data["fit"]) >= {"c0", "c1", "c2", "c3", "c4", "r2", "max_residual"}
    rows = list(csv.DictReader((tmp_path / "tracking.csv").open()))
    assert len(rows) == data["samples"] > 100
    x = np.array([[float(r[c]) for c in ("T", "J", "T_rate", "J_accel")] for r in rows])
    y = np.array([float(r["bound"]) for r in rows])
    reached = np.array([r["reached"] == "True" for r in rows])
    assert np.all(predict(data["bound"], x[reached]) >= y[reached])
    assert np.ptp(x[:, 2]) > 1.0 and np.ptp(x[:, 3]) > 1.0  # T' and J'' vary
    assert (tmp_path / "tracking.png").exists()
    # a positive J_des'' lowers |nu_J| (ring lever arm -1 / sqrt(2 M J), docs)
    assert -0.2 < data["sensitivity"]["J_accel"] < 0


def test_check_design_point_prediction():
    fit = {"bound": {"c0": 10.0, "c1": 1.0, "c2": -0.5}}
    inside = check_design_point(10, 12, 17, fit=fit)
    assert inside["predicted"] == pytest.approx(14.0) and inside["margin"] == pytest.approx(3.0)
    assert inside["inside"] and not inside["extrapolated"]
    outside = check_design_point(10, 12, 13, fit=fit)
    assert not outside["inside"] and outside["margin"] == pytest.approx(-1.0)
    assert check_design_point(30, 12, 100, fit=fit)["extrapolated"]
    with pytest.raises(ValueError, match=r"lacks \['c3', 'c4'\]"):
        check_design_point(10, 12, 17, t_rate=1.0, fit=fit)
    tracking = {"bound": {"c0": 10.0, "c1": 1.0, "c2": -0.5, "c3": 2.0, "c4": 0.5}}
    res = check_design_point(10, 12, 17, t_rate=1.0, j_accel=2.0, fit=tracking)
    assert res["predicted"] == pytest.approx(17.0) and res["inside"]


def test_check_cli_with_fit_and_simulation(sweep, capsys):
    out, data = sweep
    fit = str(out / "envelope.json")
    b = data["bound"]
    plane = b["c0"] + b["c1"] * 10 + b["c2"] * 12
    base = ["envelope-check", "--T", "10", "--J", "12", "--fit", fit, *SHORT_ARGS]
    assert main([*base, "--u-max", str(plane + 1)]) == 0
    assert "INSIDE" in capsys.readouterr().out
    assert main([*base, "--u-max", str(plane - 1)]) == 1
    assert "OUTSIDE" in capsys.readouterr().out
    # a generous bound is feasible in closed loop, a tiny one is not
    assert main([*base, "--u-max", str(plane + 50), "--simulate"]) == 0
    assert "feasible" in capsys.readouterr().out
    assert main([*base, "--u-max", "2", "--simulate", "--json"]) == 1
    res = json.loads(capsys.readouterr().out)
    assert res["simulation"]["feasible"] is False and res["simulation"]["infeasible_steps"] > 0


@pytest.mark.parametrize(
    "argv, message",
    [
        (["envelope", "--grid", "1"], "grid must be an integer >= 2, got 1"),
        (["envelope", "--tol", "-0.5"], "tol (N) must be a finite number > 0, got -0.5"),
        (["envelope", "--members", "1"], "num_members must be an integer >= 2, got 1"),
        (["envelope", "--steady-fraction", "1.5"], "steady_fraction must be in (0, 1], got 1.5"),
        (["envelope", "--t-range", "20", "5"], "t_range must satisfy 0 < low < high"),
        (["envelope", "--address", "auto"], "--address auto needs --ray"),
        (["envelope", "--tracking", "--amplitude-t", "6"], "amplitude_t=6.0 must be below"),
        (["envelope-check", "--T", "10", "--J", "12", "--u-max", "0"], "u_max (N) must be"),
        (["envelope-check", "--T", "10", "--J", "12", "--u-max", "-3"], "got -3.0"),
        (["envelope-check", "--T", "-1", "--J", "12", "--u-max", "3"], "T must be"),
    ],
)
def test_bad_input_names_the_value(argv, message, capsys, tmp_path):
    assert main([*argv, "--quiet"] if argv[0] == "envelope" else argv) == 2
    assert message in capsys.readouterr().err


def test_bad_config_values():
    with pytest.raises(ValueError, match="grid must be an integer >= 2, got 0"):
        EnvelopeConfig(grid=0)
    with pytest.raises(ValueError, match="tol"):
        EnvelopeConfig(tol=float("nan"))
    with pytest.raises(ValueError, match="window steps"):
        EnvelopeConfig(duration=0.001)
    with pytest.raises(ValueError, match="amplitude_j=7"):
        TrackingConfig(amplitude_j=7.0)
    with pytest.raises(FileNotFoundError, match="nope.json"):
        check_design_point(10, 12, 17, fit="nope.json")


@pytest.mark.slow
def test_ray_path_matches_local(sweep, tmp_path):
    ray = pytest.importorskip("ray", reason="ray is not installed")
    _, data = sweep
    if ray.is_initialized():
        pytest.skip("a Ray instance is already running in this process")
    res = run_envelope(
        EnvelopeConfig(grid=2, tol=TOL, **SHORT), tmp_path, ray=True, workers=2, progress=False
    )
    assert not ray.is_initialized()  # the instance it started is shut down
    assert res["timing"]["computed"] == 4 and res["failed"] == []
    local = {(p["T"], p["J"]): p for p in data["points"]}
    for p in res["points"]:
        assert p["exact"] == local[(p["T"], p["J"])]["exact"]
        assert p["experimental"] == local[(p["T"], p["J"])]["experimental"]


def test_ring_estimate_tracks_the_median_bound(sweep):
    # the physical scaling of docs/envelope.md: (2 M T + g sum(A - B r)) / (g sqrt(2 M J))
    _, data = sweep
    for p in data["points"]:
        assert 0.8 <= p["ring_estimate"] / p["median_bound"] <= 1.3, p
