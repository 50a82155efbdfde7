"""The paper's first run (Fig. 2): 20 members, T -> 1.00, J -> 200.00, pinv allocation."""

import json

import numpy as np
import pytest

from swarm_env.cli import main
from swarm_env.core.simulation import SwarmSimulation
from swarm_env.scenarios.regulation import RegulationConfig
from swarm_env.studies.regulation import run_regulation

REQUIRED = {
    "temperature_target",
    "potential_target",
    "temperature_final",
    "potential_final",
    "temperature_steady_error",
    "potential_steady_error",
    "center_error_final",
    "max_abs_u",
    "steps",
    "sim_time_s",
    "wall_time_s",
}


@pytest.fixture(scope="module")
def regulation(tmp_path_factory):
    out = tmp_path_factory.mktemp("reg")
    return run_regulation(RegulationConfig(), out), out


def test_regulation_meets_paper_targets(regulation):
    result, _ = regulation
    m = result.metrics
    assert m["temperature_steady_error"] <= 0.01
    assert m["potential_steady_error"] <= 1.0
    assert m["sliding_in_layer_steady"] is True
    assert m["center_error_final"] < 1e-6
    # it started far from the targets, so holding them is the controller's doing
    assert abs(result.series["potential"][0] - 200.0) > 100
    assert np.all(np.isfinite(result.series["u"]))


def test_regulation_writes_metrics_and_plot(regulation):
    _, out = regulation
    data = json.loads((out / "metrics.json").read_text())
    assert REQUIRED <= set(data)
    assert data["steps"] == 2000 and data["sim_time_s"] == pytest.approx(20.0)
    assert (out / "regulation.png").stat().st_size > 10_000
    series = np.load(out / "series.npz")
    assert series["temperature"].shape == (2000,)
    assert data["temperature_final"] == pytest.approx(float(series["temperature"][-1]))


def test_same_seed_same_metrics_different_seed_differs():
    a = run_regulation(RegulationConfig(duration=2.0, seed=4)).metrics
    b = run_regulation(RegulationConfig(duration=2.0, seed=4)).metrics
    c = run_regulation(RegulationConfig(duration=2.0, seed=5)).metrics
    skip = {"wall_time_s"}
    assert {k: v for k, v in a.items() if k not in skip} == {
        k: v for k, v in b.items() if k not in skip
    }
    assert a["temperature_final"] != c["temperature_final"]


def test_failed_run_keeps_what_it_finished(tmp_path, monkeypatch):
    original = SwarmSimulation.step
    calls = {"n": 0}

    def flaky(self, nu=None):
        calls["n"] += 1
        if calls["n"] > 50:
            raise FloatingPointError("injected failure")
        return original(self, nu)

    monkeypatch.setattr(SwarmSimulation, "step", flaky)
    with pytest.raises(RuntimeError, match="failed after 50 steps"):
        run_regulation(RegulationConfig(duration=2.0), tmp_path)
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert data["steps"] == 50 and "injected failure" in data["error"]


def test_cli_run_regulation(tmp_path, capsys):
    code = main(
        [
            "run",
            "regulation",
            "--out",
            str(tmp_path),
            "--duration",
            "1",
            "--members",
            "8",
            "--quiet",
        ]
    )
    assert code == 0
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert data["steps"] == 100 and data["config"]["num_members"] == 8
    assert "temperature_final" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "regulation", "--members", "1"], "at least 2 members"),
        (["run", "regulation", "--duration", "-3"], "number > 0"),
        (["run", "nowhere"], "invalid choice"),
    ],
)
def test_cli_bad_input_is_a_clear_error(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
