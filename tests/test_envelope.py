"""Operational envelope (paper II.C, eqs. 33-40): one experiment, two measurements.

The computed grid of the module fixture is 3 x 3 over the paper's domain with two
initial conditions per point and 1 s windows (the study uses 6 x 6, five, 3.2 s).
"""

import ast
import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from swarm_env.cli import main
from swarm_env.core.model import SwarmModel
from swarm_env.core.simulation import BoundSchedule, SwarmSimulation
from swarm_env.core.sliding import SlidingController
from swarm_env.errors import InvalidValueError
from swarm_env.studies.envelope import (
    EnvelopeConfig,
    ThresholdSearch,
    TrackingConfig,
    Trial,
    check_design_point,
    conservative_bound,
    fit_linear,
    initial_condition,
    measure_initial_condition,
    mill_state,
    predict,
    run_envelope,
    threshold_of,
)
from swarm_env.studies.envelope.mill import regulation_reference
from swarm_env.studies.envelope.runs import WindowLP, pinv_transient, qp_window

PACKAGE = Path(__file__).resolve().parents[1] / "swarm_env" / "studies" / "envelope"
SHORT = {"duration": 5.0, "steady_fraction": 0.2, "initial_conditions": 2}
SHORT_ARGS = ["--duration", "5", "--steady-fraction", "0.2", "--ics", "2"]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """A 3 x 3 grid over the paper's domain, run through the CLI on two workers."""
    out = tmp_path_factory.mktemp("envelope")
    args = ["envelope", "--out", str(out), "--grid", "3", "--quiet", "--workers", "2"]
    assert main([*args, *SHORT_ARGS]) == 0
    return out, json.loads((out / "envelope.json").read_text())


# --------------------------------------------------------------------------- search


def _search(feasible, start=20.0, guess=10.0, floor=1.0, rel_tol=0.005, extra=()):
    search = ThresholdSearch(lambda u: (feasible(u), {}), rel_tol=rel_tol)
    search.from_above(start, guess, floor)
    search.refine()
    search.verify(extra)
    return search


def _clean_above(trials, threshold):
    return all(t.feasible for t in trials if t.bound >= threshold)


def test_search_finds_a_monotone_threshold_from_above():
    search = _search(lambda u: u >= 9.3)
    thr, low = search.threshold, search.lower
    assert low < 9.3 <= thr and thr - low <= 0.005 * thr
    assert search.trials[0].phase == "start" and search.trials[0].bound == 20.0
    assert _clean_above(search.trials, thr) and search.monotone
    # verification ran above the threshold
    assert any(t.phase == "verify" and t.bound > thr for t in search.trials)


def test_search_moves_above_a_verified_violation():
    # infeasible again in a band above the first threshold: the threshold must end
    # above the band, with every larger tried bound feasible
    band = (10.85, 11.0)  # the descent (11.6, 10.8, ...) passes it; a verify bound hits it
    search = _search(lambda u: u >= 10.0 and not band[0] <= u <= band[1], extra=(10.9,))
    assert not search.monotone and search.violations
    assert search.threshold > band[1] and search.lower >= band[0]
    assert _clean_above(search.trials, search.threshold)
    assert search.threshold - search.lower <= 0.005 * search.threshold


def test_threshold_definition_on_given_trials():
    trials = [Trial(u, f, "x") for u, f in ((20, True), (15, True), (14, False), (13, True))]
    assert threshold_of(trials) == (15, 14)
    assert threshold_of([Trial(5, False, "x")])[0] == math.inf
    assert threshold_of([Trial(5, True, "x")]) == (5, 0.0)


# --------------------------------------------------------------------------- runs


def test_mill_state_has_the_asked_temperature_and_potential():
    config = EnvelopeConfig()
    model = SwarmModel(config.params)
    x, v = mill_state(4, 7.0, 9.0, np.random.default_rng(3), noise=0.0)
    out = model.outputs(x, v)
    assert out.temperature == pytest.approx(7.0) and out.potential == pytest.approx(9.0)
    assert np.allclose(out.center, 0.0, atol=1e-12)
    # seeded: the same seed gives the same state at every grid point
    a, b = initial_condition(config, 4), initial_condition(config, 4)
    assert np.array_equal(a[0], b[0]) and not np.array_equal(a[0], initial_condition(config, 5)[0])


def test_trial_is_the_bound_schedule_closed_loop():
    config = EnvelopeConfig(duration=3.0, steady_fraction=0.25)
    model = SwarmModel(config.params)
    ref = regulation_reference(12.0, 8.0)
    x0, v0 = initial_condition(config, 0)
    transient = pinv_transient(model, ref, config, x0, v0)
    u = 0.97 * transient.window.max_abs_u  # active somewhere in the window
    trial = qp_window(model, ref, config, transient.snapshot, u, stop_at_infeasible=False)
    full = SwarmSimulation(
        model,
        ref,
        controller=SlidingController(config.gains),
        dt=config.dt,
        allocation="qp",
        bounds=BoundSchedule(1e12, u, transient.snapshot[2]),
    )
    full.reset(x0, v0)
    infeasible = 0
    for i in range(config.steps):
        if i == config.window_start:
            assert np.array_equal(full.x, transient.snapshot[0])
        rec = full.step()
        infeasible += i >= config.window_start and not rec.allocation.feasible
    assert infeasible == trial.infeasible_steps
    assert trial.max_abs_u <= u * (1 + 1e-12)


def test_pruned_maximum_is_the_true_maximum():
    config = EnvelopeConfig(duration=3.0, steady_fraction=0.3)
    model = SwarmModel(config.params)
    ref = regulation_reference(20.0, 5.0)
    transient = pinv_transient(model, ref, config, *initial_condition(config, 1))
    bound = transient.window.max_abs_u * 0.99
    run = qp_window(model, ref, config, transient.snapshot, bound, record=True)
    lp = WindowLP(run)
    lp.samples(config.lp_stride)
    pruned, _ = lp.maximum()
    assert len(lp.values) < len(lp)  # pruning saved LPs
    brute = max(WindowLP(run)(j) for j in range(len(lp)))
    assert pruned == brute


def test_exact_never_exceeds_experimental_and_the_bound_below_fails():
    config = EnvelopeConfig(duration=4.0, steady_fraction=0.25, initial_conditions=1)
    res = measure_initial_condition(regulation_reference(20.0, 5.0), config, seed=3)
    assert res["exact"] <= res["experimental"] * (1 + 1e-6)
    assert res["rel_diff"] <= config.agreement_tol
    assert res["experimental"] - res["lower"] <= config.rel_tol * res["experimental"]
    tried = {t["bound"]: t["feasible"] for t in res["trials"]}
    assert tried[res["lower"]] is False
    assert all(f for u, f in tried.items() if u >= res["experimental"])
    # the search started where the QP reproduces the unbounded loop
    assert res["trials"][0]["phase"] == "start" and res["trials"][0]["feasible"]
    assert res["trials"][0]["bound"] >= res["pinv_max_u"]


# --------------------------------------------------------------------------- grid


def test_envelope_json_keeps_its_shape(sweep):
    out, data = sweep
    assert {"points", "fit", "bound", "paper", "config", "statistic", "agreement"} <= set(data)
    assert set(data["fit"]) >= {"c0", "c1", "c2", "r2"} and set(data["bound"]) >= {"c0", "c1"}
    assert data["paper"] == {"c0": 12.0, "c1": 1.45, "c2": -0.20}
    assert len(data["points"]) == 9
    for p in data["points"]:
        assert {"T", "J", "exact", "experimental", "reached"} <= set(p)
        assert isinstance(p["reached"], bool) and isinstance(p["exact"], float)
        assert len(p["ics"]) == 2 and [ic["seed"] for ic in p["ics"]] == [0, 1]
    rows = list(csv.DictReader((out / "envelope.csv").open()))
    assert len(rows) == 9 and float(rows[0]["experimental"]) == data["points"][0]["experimental"]
    for name in ("envelope.png", "envelope-surface.png", "envelope-residuals.png"):
        assert (out / name).stat().st_size > 10_000


def test_point_statistic_is_the_worst_initial_condition(sweep):
    _, data = sweep
    assert data["statistic"] == "worst"
    for p in data["points"]:
        exp = [ic["experimental"] for ic in p["ics"]]
        assert p["experimental"] == max(exp) == p["experimental_worst"]
        assert p["experimental_median"] == pytest.approx(np.median(exp))
        assert p["exact"] == max(ic["exact"] for ic in p["ics"])


def test_every_point_is_reached_without_near_collisions(sweep):
    _, data = sweep
    assert data["unreached"] == [] and data["failed"] == []
    for p in data["points"]:
        assert p["reached"] and p["settled_fraction"] >= 0.99
        assert p["T_rel_error_max"] < 0.02 and p["J_rel_error_max"] < 0.02
        assert p["min_distance"] > 1.0, p  # members stay a metre apart or more


def test_feasibility_is_monotone_over_the_tried_bounds(sweep):
    _, data = sweep
    for p in data["points"]:
        assert p["monotone"] and p["verified"]
        for ic in p["ics"]:
            tried = [(t["bound"], t["feasible"]) for t in ic["trials"]]
            above = [f for u, f in tried if u >= ic["experimental"]]
            assert all(above) and len(above) >= 5
            below = [u for u, f in tried if not f]
            assert max(below) == ic["lower"] < ic["experimental"]
            assert ic["experimental"] - ic["lower"] <= 0.005 * ic["experimental"]
            # verified at the multiples of the point's statistic, for every initial condition
            for bound in p["verify_bounds"]:
                assert dict(tried)[bound] is True


def test_exact_and_experimental_agree_within_ten_percent(sweep):
    _, data = sweep
    for p in data["points"]:
        for ic in p["ics"]:
            assert ic["exact"] <= ic["experimental"] * (1 + 1e-6)
            assert ic["rel_diff"] <= 0.1
        assert abs(p["rel_diff"]) <= 0.1 and p["agrees"]
    assert data["agreement"]["within"] == 9
    assert data["agreement"]["max_rel_diff"] == max(abs(p["rel_diff"]) for p in data["points"])


def test_fit_has_r2_above_0_9_and_the_paper_signs(sweep):
    _, data = sweep
    fit = data["fit"]
    assert fit["r2"] >= 0.9 and fit["n"] == 9
    assert fit["c1"] > 0 and fit["c2"] < 0 and data["signs"]["matches_paper"]
    x = np.array([[p["T"], p["J"]] for p in data["points"]])
    y = np.array([p["experimental"] for p in data["points"]])
    assert fit_linear(x, y)["r2"] == pytest.approx(fit["r2"])
    exp = {(p["T"], p["J"]): p["experimental"] for p in data["points"]}
    for j in (5.0, 12.5, 20.0):
        assert exp[(20.0, j)] > exp[(5.0, j)]  # grows with T
    for t in (5.0, 12.5, 20.0):
        assert exp[(t, 5.0)] > exp[(t, 20.0)]  # falls with J


def test_conservative_plane_lies_above_every_point(sweep):
    _, data = sweep
    for p in data["points"]:
        plane = predict(data["bound"], np.array([p["T"], p["J"]]))[0]
        assert plane >= p["experimental"] and plane >= p["exact"]
        assert plane >= max(ic["experimental"] for ic in p["ics"])
    assert data["bound"]["c1"] == data["fit"]["c1"] and data["bound"]["shift"] >= 0


def test_resume_loads_every_point(sweep):
    out, data = sweep
    again = run_envelope(EnvelopeConfig(grid=3, **SHORT), out, progress=False, plot=False)
    assert again["timing"]["computed"] == 0 and again["timing"]["loaded"] == 9
    assert again["fit"] == data["fit"]


def test_timings_split_into_lp_qp_and_runs(sweep):
    _, data = sweep
    t = data["timing"]
    assert 0 < t["qp_s"] < t["trial_s"] and t["lp_s"] > 0 and t["sim_s"] > 0
    assert t["sim_s"] + t["trial_s"] + t["lp_s"] <= t["cpu_s"] * (1 + 1e-9)


# --------------------------------------------------------------------------- check


def _check_json(capsys, argv):
    code = main(argv)
    return code, json.loads(capsys.readouterr().out)


def test_check_json_fields_are_typed(sweep, capsys):
    out, data = sweep
    p = data["points"][4]
    base = ["envelope-check", "--T", str(p["T"]), "--J", str(p["J"]), "--json"]
    base += ["--fit", str(out / "envelope.json")]
    plane = predict(data["bound"], np.array([p["T"], p["J"]]))[0]
    code, res = _check_json(capsys, [*base, "--u-max", str(plane + 1.0), "--simulate"])
    assert code == 0
    assert res["inside_bound"] is True and isinstance(res["simulated_feasible"], bool)
    assert isinstance(res["threshold"], float) and isinstance(res["margin"], float)
    assert res["margin"] == pytest.approx(1.0) and res["bound"] == pytest.approx(plane)
    assert res["grid_threshold"] == pytest.approx(p["experimental"])
    code, res = _check_json(capsys, [*base, "--u-max", str(0.5 * p["experimental"]), "--simulate"])
    assert code == 1 and res["inside_bound"] is False and res["simulated_feasible"] is False
    assert res["margin"] < 0


@pytest.mark.parametrize("factor", [1.1, 1.35, 1.7])
def test_multiples_of_a_corner_threshold_simulate_feasible(sweep, factor):
    out, data = sweep
    for p in data["points"]:
        if p["T"] in (5.0, 20.0) and p["J"] in (5.0, 20.0):
            res = check_design_point(
                p["T"], p["J"], factor * p["experimental"], fit=out / "envelope.json", simulate=True
            )
            assert res["simulated_feasible"] is True, (p["T"], p["J"], factor)
            assert len(res["simulation"]["initial_conditions"]) == 2


@pytest.mark.slow
@pytest.mark.parametrize("factor", [1.1, 1.35, 1.7])
def test_multiples_of_every_threshold_simulate_feasible(sweep, factor):
    out, data = sweep
    for p in data["points"]:
        res = check_design_point(
            p["T"], p["J"], factor * p["experimental"], fit=out / "envelope.json", simulate=True
        )
        assert res["simulated_feasible"] is True, (p["T"], p["J"], factor)


def test_check_prediction_from_coefficients():
    fit = {"bound": {"c0": 10.0, "c1": 1.0, "c2": -0.5}}
    inside = check_design_point(10, 12, 17, fit=fit)
    assert inside["bound"] == pytest.approx(14.0) and inside["margin"] == pytest.approx(3.0)
    assert inside["inside_bound"] is True and not inside["extrapolated"]
    outside = check_design_point(10, 12, 13, fit=fit)
    assert outside["inside_bound"] is False and outside["margin"] == pytest.approx(-1.0)
    assert check_design_point(30, 12, 100, fit=fit)["extrapolated"]
    with pytest.raises(InvalidValueError, match=r"lacks \['c3', 'c4'\]"):
        check_design_point(10, 12, 17, t_rate=1.0, fit=fit)
    tracking = {"bound": {"c0": 10.0, "c1": 1.0, "c2": -0.5, "c3": 2.0, "c4": 0.5}}
    res = check_design_point(10, 12, 17, t_rate=1.0, j_accel=2.0, fit=tracking)
    assert res["bound"] == pytest.approx(17.0) and res["inside_bound"]


# --------------------------------------------------------------------------- fits, input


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
    with pytest.raises(InvalidValueError, match="at least 3 points"):
        fit_linear(x[:2], y[:2])


@pytest.mark.parametrize(
    "argv, message",
    [
        (["envelope", "--grid", "1"], "grid must be an integer >= 2, got 1"),
        (["envelope", "--rel-tol", "-0.5"], "rel_tol must be in (0, 0.5), got -0.5"),
        (["envelope", "--members", "1"], "num_members must be an integer >= 2, got 1"),
        (["envelope", "--ics", "0"], "initial_conditions must be an integer >= 1, got 0"),
        (["envelope", "--statistic", "max"], "statistic must be one of ['worst', 'median']"),
        (["envelope", "--steady-fraction", "1.5"], "steady_fraction must be in (0, 1), got 1.5"),
        (["envelope", "--t-range", "20", "5"], "t_range must satisfy 0 < low < high"),
        (["envelope", "--address", "auto"], "--address auto needs --ray"),
        (["envelope", "--tracking", "--amplitude-t", "7.5"], "amplitude_t=7.5 must be below"),
        (["envelope", "--tracking", "--rates", "1", "2", "3"], "--rates takes pairs"),
        (["envelope-check", "--T", "10", "--J", "12", "--u-max", "0"], "u_max (N) must be"),
        (["envelope-check", "--T", "10", "--J", "12", "--u-max", "-3"], "got -3.0"),
        (["envelope-check", "--T", "-1", "--J", "12", "--u-max", "3"], "T must be"),
        (["envelope-check", "--T", "1", "--J", "1", "--u-max", "3", "--fit", "nope.json"], "nope"),
    ],
)
def test_bad_input_names_the_value(argv, message, capsys, tmp_path):
    if argv[0] == "envelope":
        argv = [*argv, "--quiet", "--out", str(tmp_path)]
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_bad_config_values():
    with pytest.raises(InvalidValueError, match="grid must be an integer >= 2, got 0"):
        EnvelopeConfig(grid=0)
    with pytest.raises(InvalidValueError, match="rel_tol"):
        EnvelopeConfig(rel_tol=float("nan"))
    with pytest.raises(InvalidValueError, match="window steps"):
        EnvelopeConfig(duration=0.001)
    with pytest.raises(InvalidValueError, match=r"verify_factors\[1\] must be"):
        EnvelopeConfig(verify_factors=(1.1, 0.9))
    with pytest.raises(InvalidValueError, match="amplitude_j=7"):
        TrackingConfig(amplitude_j=7.0)
    with pytest.raises(InvalidValueError, match="rates must be a non-empty sequence"):
        TrackingConfig(rates=((1.0,),))


def test_config_round_trips_through_json():
    for cfg in (EnvelopeConfig(grid=3, statistic="median"), TrackingConfig(rates=((1, 3),))):
        data = json.loads(json.dumps(cfg.to_dict()))
        assert type(cfg).from_dict(data).to_dict() == cfg.to_dict()


def test_modules_are_small_and_import_no_upper_layer():
    for path in PACKAGE.glob("*.py"):
        text = path.read_text()
        assert text.count("\n") <= 400, path.name
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.ImportFrom) and node.module:
                assert not node.module.startswith(
                    ("swarm_env.envs", "swarm_env.rl", "swarm_env.cli")
                )


def test_bench_is_found_in_the_checkout():
    from swarm_env.cli.envelope import _bench_module

    bench = _bench_module()
    assert callable(bench.bench_envelope) and callable(bench.format_bench)
    text = bench.format_bench(
        {
            "points": 4,
            "grid": 2,
            "initial_conditions": 1,
            "cores": 2,
            "rows": [
                {
                    "workers": 1,
                    "wall_s": 10.0,
                    "speedup": 1.0,
                    "pool_efficiency": 0.99,
                    "process_s": 9.8,
                    "cores_obtained": 0.98,
                    "speedup_own_cores": 1.0,
                    "load_before": 0.1,
                    "load_after": 1.0,
                },
                {
                    "workers": 2,
                    "wall_s": 5.5,
                    "speedup": 10 / 5.5,
                    "pool_efficiency": 0.9,
                    "process_s": 9.9,
                    "cores_obtained": 1.8,
                    "speedup_own_cores": 1.79,
                    "load_before": 1.0,
                    "load_after": 2.0,
                },
            ],
            "cpu_s": 9.9,
            "process_s": 9.5,
            "sim_s": 2.0,
            "trial_s": 6.0,
            "qp_s": 2.0,
            "lp_s": 1.5,
            "lp_calls": 1000,
            "qp_steps": 10000,
            "lp_ms_per_call": 1.5,
            "qp_us_per_step": 200,
        }
    )
    assert "1.82" in text and "15.2 %" in text  # speed-up and the LP's share


# --------------------------------------------------------------------------- slow


@pytest.mark.slow
def test_tracking_fit_has_rate_terms_and_bounds_every_case(tmp_path):
    args = ["envelope", "--tracking", "--out", str(tmp_path), "--grid", "2", "--quiet"]
    args += ["--duration", "5", "--steady-fraction", "0.3", "--workers", "2"]
    assert main(args) == 0
    data = json.loads((tmp_path / "tracking.json").read_text())
    assert set(data["fit"]) >= {"c0", "c1", "c2", "c3", "c4", "r2", "max_residual"}
    assert len(data["points"]) == 12  # 4 offsets x 3 rate pairs
    for p in data["points"]:
        x = np.array([p["T0"], p["J0"], p["T_rate"], p["J_accel"]])
        assert predict(data["bound"], x)[0] >= p["experimental"]
        assert p["exact"] <= p["experimental"] * (1 + 1e-6) and abs(p["rel_diff"]) <= 0.1
        assert p["monotone"]
    rates = {(p["T_rate"], p["J_accel"]) for p in data["points"]}
    assert rates == {(2.0, 2.0), (4.0, 2.0), (2.0, 8.0)}
    assert (tmp_path / "tracking.png").exists()


@pytest.mark.slow
def test_ray_path_matches_local(tmp_path):
    ray = pytest.importorskip("ray", reason="ray is not installed")
    if ray.is_initialized():
        pytest.skip("a Ray instance is already running in this process")
    config = EnvelopeConfig(grid=2, duration=4.5, steady_fraction=0.2, initial_conditions=1)
    local = run_envelope(config, tmp_path / "local", workers=1, progress=False, plot=False)
    res = run_envelope(config, tmp_path / "ray", ray=True, workers=2, progress=False, plot=False)
    assert not ray.is_initialized()  # the instance it started is shut down
    assert res["timing"]["computed"] == 4 and res["failed"] == []
    by_point = {(p["T"], p["J"]): p for p in local["points"]}
    for p in res["points"]:
        assert p["exact"] == by_point[(p["T"], p["J"])]["exact"]
        assert p["experimental"] == by_point[(p["T"], p["J"])]["experimental"]
        assert p["ics"][0]["trials"] == by_point[(p["T"], p["J"])]["ics"][0]["trials"]
