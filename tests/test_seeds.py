"""Seed sweeps: parsing, resumable runs through the sweep runner, CSV and summary."""

from __future__ import annotations

import csv
import json

import pytest

from swarm_env.cli import main
from swarm_env.errors import InvalidValueError, StaleResultError
from swarm_env.studies.seeds import METRICS, parse_seeds, run_seeds, summarize


def test_parse_seeds():
    assert parse_seeds("0-3") == [0, 1, 2, 3]
    assert parse_seeds("7") == [7]
    assert parse_seeds("0-1,5,9-10") == [0, 1, 5, 9, 10]
    for bad in ("", "a-b", "3-1", "-2", "1,1", "0-2,2"):
        with pytest.raises(InvalidValueError, match="seeds"):
            parse_seeds(bad)


def test_summary_takes_the_bad_side_of_each_metric():
    rows = {s: {"temperature_steady_error": 0.01 * s, "min_robot_distance": 2.0 - 0.01 * s}
            for s in range(100)}  # fmt: skip
    summ = summarize(rows)
    t, d = summ["temperature_steady_error"], summ["min_robot_distance"]
    assert t["worst"] == pytest.approx(0.99) and t["worst_seed"] == 99
    assert t["median"] == pytest.approx(0.495) and t["p95"] == pytest.approx(0.9405)
    assert d["worst"] == pytest.approx(1.01) and d["worst_seed"] == 99
    assert d["p95"] == pytest.approx(2.0 - 0.9405)  # the 5th percentile of a distance


@pytest.mark.slow
def test_seed_sweep_writes_csv_and_summary_and_resumes(tmp_path):
    settings = {"duration": 1.0, "window": 0.05}
    first = run_seeds("wmr-circle", [3, 4], tmp_path, settings=settings, workers=1,
                      progress=False)  # fmt: skip
    assert first.report.done == ["seed-3", "seed-4"] and not first.report.failed
    with open(tmp_path / "seeds.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["seed"] for r in rows] == ["3", "4"] and set(METRICS) <= set(rows[0])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["settings"] == {"scenario": "wmr-circle", **settings}
    assert summary["robot_collisions"]["seeds"] == 2
    assert "| temperature_steady_error |" in (tmp_path / "summary.md").read_text()
    again = run_seeds("wmr-circle", [3, 4, 5], tmp_path, settings=settings, workers=1,
                      progress=False)  # fmt: skip
    assert again.report.skipped == ["seed-3", "seed-4"] and again.report.done == ["seed-5"]
    assert again.rows[3] == first.rows[3]
    with pytest.raises(StaleResultError):
        run_seeds("wmr-circle", [3], tmp_path, settings={"duration": 2.0}, workers=1,
                  progress=False)  # fmt: skip


def test_bad_sweep_settings_fail_before_any_job(tmp_path):
    with pytest.raises(TypeError, match="unknown seed sweep option"):
        run_seeds("wmr-circle", [0], tmp_path, settings={"gain": 3}, progress=False)
    with pytest.raises(ValueError, match="whole number of control periods"):
        run_seeds("wmr-circle", [0], tmp_path, settings={"window": 0.03}, progress=False)
    with pytest.raises(ValueError, match="allocation must be one of"):
        run_seeds("wmr-circle", [0], tmp_path, settings={"allocation": "x"}, progress=False)
    with pytest.raises(ValueError, match="scenario must be one of"):
        run_seeds("regulation", [0], tmp_path, progress=False)
    assert not (tmp_path / "results").exists() or not any((tmp_path / "results").iterdir())


@pytest.mark.slow
def test_cli_seeds_plain_allocation(tmp_path, capsys):
    code = main(["seeds", "wmr-circle", "--seeds", "0", "--out", str(tmp_path), "--duration",
                 "0.5", "--workers", "1", "--allocation", "plain", "--quiet"])  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    assert "1 seeds run" in out and "summary_md" in out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["settings"]["allocation"] == "plain"
    assert summary["safety_steps"]["worst"] == 0
