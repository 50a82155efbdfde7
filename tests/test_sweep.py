"""Resumable parallel sweeps (swarm_env.studies.sweep): local processes, in-process and Ray."""

import json
import os
import uuid
from pathlib import Path

import pytest

from swarm_env.studies.sweep import SweepReport, load_results, run_sweep, write_json_atomic


def _count_calls(params: dict) -> dict:
    """Job that leaves one file per call, raises or kills its worker on request."""
    calls = Path(params["calls"])
    (calls / f"{params['i']}.{uuid.uuid4().hex}").touch()
    if params.get("raise_if_no") and not Path(params["raise_if_no"]).exists():
        raise RuntimeError(f"job {params['i']} failed on purpose")
    if params.get("die"):
        os._exit(3)  # kills the worker process, as a segfault or OOM kill would
    return {"square": params["i"] ** 2}


def _calls(folder: Path) -> dict[int, int]:
    counts: dict[int, int] = {}
    for p in folder.iterdir():
        i = int(p.name.split(".")[0])
        counts[i] = counts.get(i, 0) + 1
    return counts


def _jobs(calls: Path, n: int, extra: dict | None = None) -> list:
    extra = extra or {}
    return [(f"job{i}", {"i": i, "calls": str(calls), **extra.get(i, {})}) for i in range(n)]


@pytest.mark.parametrize("workers", [1, 2])
def test_results_saved_per_job(tmp_path, workers):
    calls = tmp_path / "calls"
    calls.mkdir()
    report = run_sweep(
        _jobs(calls, 5), _count_calls, tmp_path / "out", workers=workers, progress=False
    )
    assert isinstance(report, SweepReport)
    assert sorted(report.done) == [f"job{i}" for i in range(5)]
    assert report.skipped == [] and report.failed == [] and report.ok
    assert report.results["job3"] == {"square": 9}
    stored = json.loads((tmp_path / "out" / "results" / "job3.json").read_text())
    assert stored["key"] == "job3" and stored["result"] == {"square": 9}
    assert stored["params"]["i"] == 3 and stored["elapsed_s"] >= 0
    assert load_results(tmp_path / "out")["job4"] == {"square": 16}
    # atomic writes leave no temporary files behind
    assert not [p for p in (tmp_path / "out" / "results").iterdir() if p.suffix != ".json"]
    if workers == 1:
        assert _calls(calls) == {i: 1 for i in range(5)}


def test_failure_is_recorded_and_resume_recomputes_nothing_finished(tmp_path):
    calls = tmp_path / "calls"
    calls.mkdir()
    flag = tmp_path / "fixed"  # job 2 fails until this file exists
    jobs = _jobs(calls, 6, {2: {"raise_if_no": str(flag)}})
    out = tmp_path / "out"
    first = run_sweep(jobs, _count_calls, out, workers=2, progress=False)
    assert first.failed == ["job2"]
    assert "failed on purpose" in first.errors["job2"]
    assert sorted(first.done) == ["job0", "job1", "job3", "job4", "job5"]
    failed = json.loads((out / "failed" / "job2.json").read_text())
    assert "RuntimeError" in failed["traceback"] and failed["params"]["i"] == 2
    assert _calls(calls) == {i: 1 for i in range(6)}

    flag.touch()
    second = run_sweep(jobs, _count_calls, out, workers=2, progress=False)
    assert second.done == ["job2"] and second.failed == []
    assert sorted(second.skipped) == ["job0", "job1", "job3", "job4", "job5"]
    assert second.results["job4"] == {"square": 16}  # loaded from disk
    assert sorted(second.results) == [f"job{i}" for i in range(6)]
    # only the failed job ran again; its stale failure record is gone
    assert _calls(calls) == {0: 1, 1: 1, 2: 2, 3: 1, 4: 1, 5: 1}
    assert not (out / "failed" / "job2.json").exists()

    third = run_sweep(jobs, _count_calls, out, workers=2, progress=False)
    assert third.done == [] and len(third.skipped) == 6
    assert _calls(calls)[2] == 2


def test_subset_then_full_sweep_resumes(tmp_path):
    calls = tmp_path / "calls"
    calls.mkdir()
    jobs = _jobs(calls, 6)
    run_sweep(jobs[:3], _count_calls, tmp_path / "out", workers=1, progress=False)
    full = run_sweep(jobs, _count_calls, tmp_path / "out", workers=2, progress=False)
    assert sorted(full.skipped) == ["job0", "job1", "job2"]
    assert sorted(full.done) == ["job3", "job4", "job5"]
    assert _calls(calls) == {i: 1 for i in range(6)}


def test_worker_that_dies_is_reported_and_others_finish(tmp_path):
    calls = tmp_path / "calls"
    calls.mkdir()
    jobs = _jobs(calls, 6, {1: {"die": True}})
    report = run_sweep(jobs, _count_calls, tmp_path / "out", workers=2, progress=False)
    assert report.failed == ["job1"]
    assert "worker process died" in report.errors["job1"]
    assert sorted(report.done) == ["job0", "job2", "job3", "job4", "job5"]
    assert (tmp_path / "out" / "failed" / "job1.json").exists()
    # resume: finished jobs are not recomputed, the dead one is retried (and dies again)
    before = _calls(calls)
    again = run_sweep(jobs, _count_calls, tmp_path / "out", workers=2, progress=False)
    assert again.failed == ["job1"] and len(again.skipped) == 5
    after = _calls(calls)
    assert all(after[i] == before[i] for i in (0, 2, 3, 4, 5))
    assert after[1] > before[1]


def test_stale_result_with_other_params_is_an_error(tmp_path):
    calls = tmp_path / "calls"
    calls.mkdir()
    run_sweep(_jobs(calls, 2), _count_calls, tmp_path / "out", workers=1, progress=False)
    changed = [("job0", {"i": 7, "calls": str(calls)})]
    with pytest.raises(ValueError, match="job0"):
        run_sweep(changed, _count_calls, tmp_path / "out", workers=1, progress=False)


def test_non_dict_result_is_a_job_failure(tmp_path):
    report = run_sweep([("a", {"x": 1})], list, tmp_path, workers=1, progress=False)
    assert report.failed == ["a"] and "must return a dict" in report.errors["a"]


@pytest.mark.parametrize(
    "jobs, kwargs, match",
    [
        ([("a", {}), ("a", {})], {}, "duplicate job key 'a'"),
        ([("../x", {})], {}, "not a valid file name"),
        ([("a", {"f": object()})], {}, "not JSON-serialisable"),
        ([("a", [1])], {}, "must be a dict"),
        ([("a", {})], {"workers": 0}, r"workers must be an integer >= 1 .*got 0"),
        ([("a", {})], {"address": "auto"}, "needs ray=True"),
    ],
)
def test_bad_input(tmp_path, jobs, kwargs, match):
    with pytest.raises(ValueError, match=match):
        run_sweep(jobs, dict, tmp_path, progress=False, **kwargs)


def test_write_json_atomic_replaces_and_rejects_bad_data(tmp_path):
    path = tmp_path / "x.json"
    write_json_atomic(path, {"a": 1})
    write_json_atomic(path, {"a": float("nan")})  # non-finite floats become null
    assert json.loads(path.read_text()) == {"a": None}
    with pytest.raises(TypeError):
        write_json_atomic(path, {"a": object()})
    assert json.loads(path.read_text()) == {"a": None}
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]


@pytest.fixture(scope="module")
def ray_instance():
    ray = pytest.importorskip("ray", reason="ray is not installed")
    ray.init(num_cpus=2, include_dashboard=False, logging_level="warning")
    yield ray
    ray.shutdown()


@pytest.mark.slow
def test_ray_uses_an_existing_instance_and_leaves_it_running(tmp_path, ray_instance):
    # builtins and package functions pickle by reference in Ray workers
    from swarm_env.studies.envelope import _regulation_job

    jobs = [(f"j{i}", {"i": i}) for i in range(4)]
    report = run_sweep(jobs, dict, tmp_path, ray=True, progress=False)
    assert sorted(report.done) == ["j0", "j1", "j2", "j3"]
    assert report.results["j2"] == {"i": 2}
    bad = run_sweep(
        [("broken", {"T": 5.0})], _regulation_job, tmp_path / "b", ray=True, progress=False
    )
    assert bad.failed == ["broken"] and "KeyError" in bad.errors["broken"]
    assert ray_instance.is_initialized()
    resumed = run_sweep(jobs, dict, tmp_path, ray=True, progress=False)
    assert resumed.done == [] and len(resumed.skipped) == 4
