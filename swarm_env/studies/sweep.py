"""Resumable parallel parameter sweeps: local processes or Ray.

A sweep is a list of jobs ``(key, params)`` and a function ``fn(params) -> dict``.
Each finished job is written at once, atomically, to ``out_dir/results/<key>.json``;
a job that raises is written to ``out_dir/failed/<key>.json`` with its traceback
and does not stop the others. Running the same sweep again loads the keys that
already have a result file instead of recomputing them (resume), and retries the
failed ones.

Backends
--------
``workers=1``
    In-process, in job order (debuggable, no pickling).
default
    :class:`concurrent.futures.ProcessPoolExecutor` on ``workers`` (default: all
    cores) processes. ``fn`` must be a picklable top-level function. A worker
    process that dies (segfault, ``os._exit``, OOM kill) breaks the pool; the jobs
    that were running then (each leaves a marker in ``out_dir/running/`` while it
    runs) are re-run one by one in a fresh single-process pool, so only the job
    that really kills its process is reported failed, and the others continue in a
    new pool.
``ray=True``
    Ray tasks (``num_cpus=1`` each, no retries) on ``ray.init(address=address)``
    or, without an address, on a local instance with ``num_cpus=workers or
    os.cpu_count()`` and no dashboard. An instance this function started is shut
    down at the end; an existing one (``ray.is_initialized()``) is used and left
    running. Ray is imported only here: the package does not require it.

Result files hold ``{"key", "params", "result", "elapsed_s", "finished_at"}``. A
stored result whose ``params`` differ from the job's raises ``ValueError`` (it was
computed for another sweep): use a new ``out_dir`` or delete the file.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import os
import re
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from swarm_env.errors import InvalidTypeError, InvalidValueError, StaleResultError

__all__ = ["SweepReport", "run_sweep", "load_results", "write_json_atomic", "KEY_PATTERN"]

#: Job keys become file names: letters, digits and ``._=+-``, not starting with a dot.
KEY_PATTERN = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9._=+-]{0,199}$")

Job = tuple[str, dict[str, Any]]


@dataclass
class SweepReport:
    """What one :func:`run_sweep` call did.

    Attributes
    ----------
    done : list of str
        Keys computed (and saved) by this call, in completion order.
    skipped : list of str
        Keys that already had a result file and were loaded instead.
    failed : list of str
        Keys whose job raised or killed its worker in this call.
    results : dict
        key -> result dict, for ``done`` and ``skipped`` keys.
    errors : dict
        key -> one-line error of each failed job (the traceback is in its file).
    wall_time_s : float
        Wall time of the call, s.
    out_dir : pathlib.Path
    """

    done: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    results: dict[str, dict[str, Any]] = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)
    wall_time_s: float = 0.0
    out_dir: Path = field(default_factory=Path)

    @property
    def ok(self) -> bool:
        """True when no job failed."""
        return not self.failed


# --------------------------------------------------------------------------- files


def _to_jsonable(value: Any) -> Any:
    """Numpy scalars/arrays to Python, non-finite floats to None (strict JSON)."""
    if isinstance(value, dict):
        return {str(k): _to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        return _to_jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def write_json_atomic(path: str | Path, data: Any) -> Path:
    """Write ``data`` as JSON so that readers see the old file or the new, never a part.

    The text goes to a temporary file in the same folder, is flushed to disk and
    renamed over ``path`` (``os.replace`` is atomic on one file system).

    Raises
    ------
    TypeError
        ``data`` is not JSON-serialisable (after numpy conversion).
    """
    path = Path(path)
    text = json.dumps(_to_jsonable(data), indent=1, allow_nan=False) + "\n"
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _canonical(params: dict[str, Any]) -> dict[str, Any]:
    """The params as they read back from JSON (tuples -> lists, numpy -> Python)."""
    return json.loads(json.dumps(_to_jsonable(params), allow_nan=False))


def load_results(out_dir: str | Path) -> dict[str, dict[str, Any]]:
    """All stored results of a sweep folder: key -> result dict (unreadable files skipped)."""
    out: dict[str, dict[str, Any]] = {}
    folder = Path(out_dir) / "results"
    for path in sorted(folder.glob("*.json")):
        try:
            out[path.stem] = json.loads(path.read_text())["result"]
        except (OSError, ValueError, KeyError):
            continue
    return out


# --------------------------------------------------------------------------- jobs


def _run_job(fn: Callable[[dict[str, Any]], dict], key: str, params: dict[str, Any]) -> dict:
    """Run one job and report the outcome; never raises for an error inside ``fn``."""
    t0 = time.perf_counter()
    try:
        result = fn(params)
        if not isinstance(result, dict):
            raise InvalidTypeError(f"job function must return a dict, got {type(result).__name__}")
        result = _canonical(result)  # fails here, in the job, if not JSON-able
        return {"ok": True, "result": result, "elapsed_s": time.perf_counter() - t0}
    except BaseException as exc:  # SystemExit / KeyboardInterrupt in a job are its failure
        return {
            "ok": False,
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(),
            "elapsed_s": time.perf_counter() - t0,
        }


def _check_jobs(jobs: Iterable[Job]) -> list[tuple[str, dict[str, Any]]]:
    checked: list[tuple[str, dict[str, Any]]] = []
    seen: set[str] = set()
    for i, job in enumerate(jobs):
        try:
            key, params = job
        except (TypeError, ValueError):
            raise InvalidValueError(f"job {i} must be a (key, params) pair, got {job!r}") from None
        if not isinstance(key, str) or not KEY_PATTERN.match(key):
            raise InvalidValueError(
                f"job key {key!r} is not a valid file name: use 1-200 letters, digits "
                "or '._=+-', not starting with '.'"
            )
        if key in seen:
            raise InvalidValueError(f"duplicate job key {key!r}")
        if not isinstance(params, dict):
            raise InvalidValueError(
                f"params of job {key!r} must be a dict, got {type(params).__name__}"
            )
        try:
            canon = _canonical(params)
        except (TypeError, ValueError) as exc:
            raise InvalidValueError(
                f"params of job {key!r} are not JSON-serialisable: {exc}"
            ) from None
        seen.add(key)
        checked.append((key, canon))
    return checked


def _check_workers(workers: int | None) -> int | None:
    if workers is None:
        return None
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise InvalidValueError(
            f"workers must be an integer >= 1 (or None for all cores), got {workers!r}"
        )
    return int(workers)


class _Writer:
    """Saves outcomes as they arrive and keeps the report and progress bar current."""

    def __init__(self, out_dir: Path, report: SweepReport, bar: tqdm) -> None:
        self.results_dir = out_dir / "results"
        self.failed_dir = out_dir / "failed"
        self.report = report
        self.bar = bar

    def __call__(self, key: str, params: dict[str, Any], outcome: dict[str, Any]) -> None:
        if outcome["ok"]:
            write_json_atomic(
                self.results_dir / f"{key}.json",
                {
                    "key": key,
                    "params": params,
                    "result": outcome["result"],
                    "elapsed_s": outcome["elapsed_s"],
                    "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                },
            )
            (self.failed_dir / f"{key}.json").unlink(missing_ok=True)
            self.report.done.append(key)
            self.report.results[key] = outcome["result"]
        else:
            write_json_atomic(
                self.failed_dir / f"{key}.json",
                {
                    "key": key,
                    "params": params,
                    "error": outcome["error"],
                    "traceback": outcome["traceback"],
                    "elapsed_s": outcome["elapsed_s"],
                },
            )
            self.report.failed.append(key)
            self.report.errors[key] = outcome["error"]
        self.bar.update(1)


# --------------------------------------------------------------------------- backends


def _run_job_marked(
    fn: Callable[[dict[str, Any]], dict], key: str, params: dict[str, Any], marker_dir: str
) -> dict:
    """:func:`_run_job` leaving ``marker_dir/key`` while it runs (to find a dead worker's job)."""
    marker = Path(marker_dir) / key
    marker.touch()
    try:
        return _run_job(fn, key, params)
    finally:
        marker.unlink(missing_ok=True)


def _died(exc: BaseException, what: str = "worker process died") -> dict[str, Any]:
    return {
        "ok": False,
        "error": f"{what}: {type(exc).__name__}: {exc}",
        "traceback": "".join(traceback.format_exception(exc)),
        "elapsed_s": math.nan,
    }


def _run_local(fn, pending, workers: int, write, marker_dir: Path) -> None:
    """Process pool; the jobs running when a worker died are retried one at a time."""
    marker_dir.mkdir(exist_ok=True)
    for stale in marker_dir.iterdir():
        stale.unlink(missing_ok=True)
    queue = list(pending)
    blind_breaks = 0
    while queue:
        lost: list[tuple[str, dict[str, Any]]] = []
        with cf.ProcessPoolExecutor(max_workers=min(workers, len(queue))) as pool:
            futures = {
                pool.submit(_run_job_marked, fn, key, params, str(marker_dir)): (key, params)
                for key, params in queue
            }
            try:
                for fut in cf.as_completed(futures):
                    key, params = futures[fut]
                    try:
                        outcome = fut.result()
                    except BrokenProcessPool:
                        lost.append((key, params))
                        continue
                    write(key, params, outcome)
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise
        # A dead worker broke the pool. Jobs with a marker were running then: one of
        # them killed it, the others were stopped with it. Alone in a pool, the guilty
        # one is caught; jobs that never started go back to a parallel pool.
        running = {p.name for p in marker_dir.iterdir()}
        queue = [job for job in lost if job[0] not in running]
        blind_breaks = 0 if running or not lost else blind_breaks + 1
        if blind_breaks >= 2:
            # The pool dies before any job starts (e.g. fn cannot be unpickled).
            for key, params in queue:
                write(key, params, _died(BrokenProcessPool("pool broke before any job ran")))
            return
        for key, params in (job for job in lost if job[0] in running):
            (marker_dir / key).unlink(missing_ok=True)
            with cf.ProcessPoolExecutor(max_workers=1) as solo:
                try:
                    outcome = solo.submit(_run_job, fn, key, params).result()
                except BrokenProcessPool as exc:
                    outcome = _died(exc)
            write(key, params, outcome)


def _run_ray(fn, pending, workers, address, write) -> None:
    import ray  # only here: Ray is an optional dependency

    started = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address, logging_level="warning")
        else:
            ray.init(
                num_cpus=workers or os.cpu_count(),
                include_dashboard=False,
                logging_level="warning",
            )
        started = True
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(_run_job)
        fn_ref = ray.put(fn)
        refs = {task.remote(fn_ref, key, params): (key, params) for key, params in pending}
        waiting = list(refs)
        while waiting:
            ready, waiting = ray.wait(waiting, num_returns=1)
            for ref in ready:
                key, params = refs[ref]
                try:
                    outcome = ray.get(ref)
                except Exception as exc:  # worker crash, lost node: the job's failure
                    outcome = _died(exc, "ray task failed")
                write(key, params, outcome)
    finally:
        if started:
            ray.shutdown()


# --------------------------------------------------------------------------- public


def run_sweep(
    jobs: Iterable[Job],
    fn: Callable[[dict[str, Any]], dict],
    out_dir: str | Path,
    *,
    workers: int | None = None,
    ray: bool = False,
    address: str | None = None,
    progress: bool = True,
    desc: str = "sweep",
) -> SweepReport:
    """Run ``fn(params)`` for every job, in parallel, saving each result as it finishes.

    Parameters
    ----------
    jobs : iterable of (str, dict)
        ``(key, params)``; keys are unique file-name-safe strings, params JSON-able.
    fn : callable
        ``fn(params) -> dict`` (JSON-able), a picklable top-level function.
    out_dir : path
        Sweep folder; ``results/`` and ``failed/`` are created in it.
    workers : int, optional
        Processes (or Ray CPUs for a local Ray instance); default all cores.
        ``workers=1`` runs in-process.
    ray : bool
        Run on Ray instead of a process pool.
    address : str, optional
        Ray cluster address (``ray=True`` only); default a local instance.
    progress : bool
        Show a tqdm progress bar (stderr).
    desc : str
        Progress bar label.

    Returns
    -------
    SweepReport

    Raises
    ------
    ValueError
        Malformed jobs, bad ``workers``, ``address`` without ``ray``, or a stored
        result computed with other params.
    """
    workers = _check_workers(workers)
    if address is not None and not ray:
        raise InvalidValueError(f"address={address!r} needs ray=True")
    if not callable(fn):
        raise InvalidTypeError(f"fn must be callable, got {type(fn).__name__}")
    checked = _check_jobs(jobs)
    out_dir = Path(out_dir)
    (out_dir / "results").mkdir(parents=True, exist_ok=True)
    (out_dir / "failed").mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    report = SweepReport(out_dir=out_dir)
    pending: list[tuple[str, dict[str, Any]]] = []
    for key, params in checked:
        path = out_dir / "results" / f"{key}.json"
        stored = None
        if path.exists():
            try:
                stored = json.loads(path.read_text())
            except (OSError, ValueError):
                stored = None  # unreadable (not ours: writes are atomic): recompute
        if stored is None or "result" not in stored:
            pending.append((key, params))
            continue
        if stored.get("params") != params:
            raise StaleResultError(
                f"{path} was computed with other params than job {key!r} now has; "
                "use a new output folder or delete the stale result"
            )
        report.skipped.append(key)
        report.results[key] = stored["result"]

    with tqdm(
        total=len(checked), initial=len(report.skipped), desc=desc, disable=not progress
    ) as bar:
        write = _Writer(out_dir, report, bar)
        if not pending:
            pass
        elif ray:
            _run_ray(fn, pending, workers, address, write)
        elif workers == 1:
            for key, params in pending:
                write(key, params, _run_job(fn, key, params))
        else:
            _run_local(fn, pending, workers or os.cpu_count() or 1, write, out_dir / "running")
    report.wall_time_s = time.perf_counter() - t0
    return report
