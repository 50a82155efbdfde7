"""Paired evaluation of policies on the same initial states (``energetic-swarm compare``).

Pairing
-------
Episode ``k`` of every policy starts from ``env.reset(seed=seed + k)``: the same
initial member state (the env draws it from its seeded generator), the same reference
and the same disturbance ``d(t)`` (the envs' disturbance is the deterministic
``2 sin t`` N along x; it is recorded per step anyway, with the time). Each policy
gets its own env instance per action mode; :func:`compare` checks that the first
observations and the recorded time and disturbance sequences agree across policies
and raises if they do not.

Metrics (per episode)
---------------------
The series are the states each action was taken at, ``t_k = k dt`` for the ``K``
steps of the episode (as ``run_wmr_circle`` records its ticks), so on the robot env
the expert's numbers are those of :func:`swarm_env.studies.wmr_circle.wmr_metrics` for the same seed
and duration:

``return``            sum of the env's rewards (default weights)
``center_rmse``       RMS of |xbar - xbar_des| over the second half, ``t >= t_{K-1}/2``, m
                      (``center_rmse_steady`` of ``wmr_metrics``)
``temperature_error`` max |T - T_des| over the last quarter (steps ``floor(0.75 K)`` on)
                      (``temperature_steady_error`` of ``swarm_metrics``)
``potential_error``   max |J - J_des| over the last quarter, m^2
                      (``potential_steady_error``)
``effort``            sum_k sum_i |u_i|^2 dt, the integral of the squared force, N^2 s
``saturated_steps``   steps whose force reached the bound (``info["saturated"]``)
``infeasible_steps``  steps whose allocation missed ``B u = nu`` (``info["infeasible"]``)
``collisions``        steps ending in a collision (``info["collision"]``; it terminates)
``steps``             steps run (fewer than asked when the episode terminated)
``success``           1 if the episode ran all its steps without termination and
                      center_rmse <= 0.25 m, temperature_error <= 0.25 T_des and
                      potential_error <= 0.1 J_des (:class:`SuccessCriteria`), else 0

Aggregates are the mean over episodes +- the half-width of the 95 % Student-t
confidence interval, ``t_{0.975, N-1} s / sqrt(N)`` (s the sample standard deviation;
undefined, written as NaN / "-", for N = 1).
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.rl.envs import make_env
from swarm_env.rl.policies import PolicySpec, make_agent, parse_policies
from swarm_env.validation import positive_int

__all__ = [
    "METRICS",
    "CompareResult",
    "EpisodeRecord",
    "SuccessCriteria",
    "compare",
    "confidence_interval",
    "episode_metrics",
    "run_episode",
    "summarize",
]

#: (key, column label, better: +1 higher / -1 lower) of each metric, in table order.
METRICS: tuple[tuple[str, str, int], ...] = (
    ("return", "return", +1),
    ("center_rmse", "center RMSE [m]", -1),
    ("temperature_error", "T err", -1),
    ("potential_error", "J err [m²]", -1),
    ("effort", "effort [N²s]", -1),
    ("saturated_steps", "sat. steps", -1),
    ("infeasible_steps", "infeas. steps", -1),
    ("collisions", "collisions", -1),
    ("steps", "steps", +1),
    ("success", "success", +1),
)


@dataclass(frozen=True)
class SuccessCriteria:
    """Thresholds of a successful episode (see the module doc).

    Attributes
    ----------
    center_rmse : float, m
    temperature_fraction : float
        Of T_des.
    potential_fraction : float
        Of J_des.
    """

    center_rmse: float = 0.25
    temperature_fraction: float = 0.25
    potential_fraction: float = 0.1


@dataclass
class EpisodeRecord:
    """One episode of one policy (arrays indexed by step, state before the step).

    Attributes
    ----------
    policy : str
    env_id : str
    action_mode : str
    episode : int
    seed : int
        The reset seed.
    obs0 : (obs_dim,) float32 array
        The first observation.
    t : (K,) array, s
    disturbance : (K, M, n) array, N
        The env's disturbance at ``t``.
    center_error, temperature, potential : (K,) arrays
    reward, u_effort, max_abs_u : (K,) arrays
    saturated, infeasible, collision : (K,) bool arrays
    terminated, truncated : bool
    termination : str or None
    metrics : dict
    """

    policy: str
    env_id: str
    action_mode: str
    episode: int
    seed: int
    obs0: np.ndarray
    t: np.ndarray
    disturbance: np.ndarray
    center_error: np.ndarray
    temperature: np.ndarray
    potential: np.ndarray
    reward: np.ndarray
    u_effort: np.ndarray
    max_abs_u: np.ndarray
    saturated: np.ndarray
    infeasible: np.ndarray
    collision: np.ndarray
    terminated: bool
    truncated: bool
    termination: str | None
    metrics: dict[str, Any] = field(default_factory=dict)


def run_episode(
    env: Any, agent: Any, seed: int, *, label: str = "", episode: int = 0
) -> EpisodeRecord:
    """Run one episode of ``agent`` on ``env`` from ``reset(seed=seed)``, recording every step.

    The episode ends on termination or truncation (the env's TimeLimit).
    """
    obs, info = env.reset(seed=int(seed))
    base = env.unwrapped
    agent.start(env, int(seed))
    dist_fn = base.task.disturbance
    m, n = base.num_members, base.dim
    cols: dict[str, list[Any]] = {
        k: []
        for k in (
            "t",
            "disturbance",
            "center_error",
            "temperature",
            "potential",
            "reward",
            "u_effort",
            "max_abs_u",
            "saturated",
            "infeasible",
            "collision",
        )
    }
    obs0 = np.array(obs, copy=True)
    state = info
    terminated = truncated = False
    while not (terminated or truncated):
        t = float(state["t"])
        cols["t"].append(t)
        cols["disturbance"].append(dist_fn(t, m) if dist_fn is not None else np.zeros((m, n)))
        cols["center_error"].append(state["center_error"])
        cols["temperature"].append(state["temperature"])
        cols["potential"].append(state["potential"])
        action = agent.act(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        cols["reward"].append(reward)
        cols["u_effort"].append(info["u_effort"])
        cols["max_abs_u"].append(info["max_abs_u"])
        cols["saturated"].append(info["saturated"])
        cols["infeasible"].append(info["infeasible"])
        cols["collision"].append(info["collision"])
        state = info
    arrays = {k: np.array(v) for k, v in cols.items()}
    for k in ("saturated", "infeasible", "collision"):
        arrays[k] = arrays[k].astype(bool)
    return EpisodeRecord(
        policy=label,
        env_id=env.spec.id if env.spec is not None else "",
        action_mode=str(base.action_mode),
        episode=int(episode),
        seed=int(seed),
        obs0=obs0,
        terminated=bool(terminated),
        truncated=bool(truncated),
        termination=info.get("termination"),
        **arrays,
    )


def episode_metrics(
    rec: EpisodeRecord,
    *,
    temperature_target: float,
    potential_target: float,
    dt: float,
    max_steps: int,
    success: SuccessCriteria = SuccessCriteria(),
) -> dict[str, Any]:
    """The metrics of one episode (definitions in the module doc)."""
    k = len(rec.t)
    half = rec.t >= rec.t[-1] / 2.0
    start = min(k - 1, int(math.floor(k * 0.75)))
    center = float(np.sqrt(np.mean(rec.center_error[half] ** 2)))
    t_err = float(np.max(np.abs(rec.temperature[start:] - temperature_target)))
    j_err = float(np.max(np.abs(rec.potential[start:] - potential_target)))
    ok = (
        not rec.terminated
        and k >= max_steps
        and center <= success.center_rmse
        and t_err <= success.temperature_fraction * temperature_target
        and j_err <= success.potential_fraction * potential_target
    )
    return {
        "return": float(np.sum(rec.reward)),
        "center_rmse": center,
        "temperature_error": t_err,
        "potential_error": j_err,
        "effort": float(np.sum(rec.u_effort) * dt),
        "saturated_steps": int(np.sum(rec.saturated)),
        "infeasible_steps": int(np.sum(rec.infeasible)),
        "collisions": int(np.sum(rec.collision)),
        "steps": int(k),
        "success": int(ok),
        "terminated": bool(rec.terminated),
        "termination": rec.termination,
    }


def confidence_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float]:
    """Mean and half-width of the Student-t confidence interval (NaN for one value)."""
    from scipy import stats

    x = np.asarray(values, dtype=float)
    mean = float(np.mean(x))
    if len(x) < 2:
        return mean, math.nan
    sem = float(np.std(x, ddof=1)) / math.sqrt(len(x))
    return mean, float(stats.t.ppf(0.5 + level / 2.0, len(x) - 1)) * sem


def summarize(records: Sequence[EpisodeRecord]) -> dict[str, Any]:
    """Mean and 95 % CI half-width of every metric over ``records`` (one policy)."""
    row: dict[str, Any] = {
        "policy": records[0].policy,
        "env_id": records[0].env_id,
        "action_mode": records[0].action_mode,
        "episodes": len(records),
    }
    for key, _, _ in METRICS:
        mean, ci = confidence_interval([r.metrics[key] for r in records])
        row[f"{key}_mean"] = mean
        row[f"{key}_ci95"] = ci
    return row


@dataclass
class CompareResult:
    """What :func:`compare` produced.

    Attributes
    ----------
    rows : list of dict
        One per policy (``comparison.csv``).
    records : dict
        policy label -> list of :class:`EpisodeRecord` (the evaluation env).
    transfer_rows : list of dict
        Models trained on another env: their rows on the training env and here.
    transfer_records : dict
        ``"<label> [<env id>]"`` -> records on the training env.
    files : dict
        name -> path of each file written.
    wall_time_s : float
    """

    rows: list[dict[str, Any]]
    records: dict[str, list[EpisodeRecord]]
    transfer_rows: list[dict[str, Any]]
    transfer_records: dict[str, list[EpisodeRecord]]
    files: dict[str, Path]
    wall_time_s: float


class _Runner:
    """Runs policies on one env id, one env instance per action mode."""

    def __init__(
        self,
        env_id: str,
        env_kwargs: Mapping[str, Any],
        steps: int | None,
        criteria: SuccessCriteria,
    ) -> None:
        self.env_id = env_id
        self.env_kwargs = dict(env_kwargs)
        self.steps = steps
        self.criteria = criteria
        self._envs: dict[str, Any] = {}

    def env(self, mode: str) -> Any:
        if mode not in self._envs:
            self._envs[mode] = make_env(
                self.env_id, mode, env_kwargs=self.env_kwargs, max_episode_steps=self.steps
            )
        return self._envs[mode]

    def run(self, spec: PolicySpec, agent: Any, seeds: Sequence[int], bar: Any) -> list:
        env = self.env(spec.action_mode)
        base = env.unwrapped
        max_steps = env.spec.max_episode_steps if env.spec is not None else None
        out = []
        for k, seed in enumerate(seeds):
            rec = run_episode(env, agent, seed, label=spec.label, episode=k)
            rec.metrics = episode_metrics(
                rec,
                temperature_target=base.task.temperature_target,
                potential_target=base.task.potential_target,
                dt=base.dt,
                max_steps=max_steps or len(rec.t),
                success=self.criteria,
            )
            out.append(rec)
            bar.update(1)
        return out

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs.clear()


def _check_pairing(records: Mapping[str, list[EpisodeRecord]]) -> None:
    """Raise unless every policy's episode k started alike and saw the same t and d(t)."""
    labels = list(records)
    ref = records[labels[0]]
    for label in labels[1:]:
        for a, b in zip(ref, records[label], strict=True):
            k = min(len(a.t), len(b.t))
            if not (
                np.array_equal(a.obs0, b.obs0)
                and np.array_equal(a.t[:k], b.t[:k])
                and np.array_equal(a.disturbance[:k], b.disturbance[:k])
            ):
                raise RuntimeError(
                    f"episode {a.episode} (seed {a.seed}) of {label!r} did not start from the "
                    f"same state or see the same disturbance as {labels[0]!r}"
                )


def compare(
    env_id: str,
    policies: str | list[str],
    out: str | Path,
    *,
    episodes: int = 10,
    seed: int = 0,
    steps: int | None = None,
    action_mode: str | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    transfer: bool = True,
    success: SuccessCriteria = SuccessCriteria(),
    progress: bool = False,
    plot: bool = True,
) -> CompareResult:
    """Run every policy on the same episodes of ``env_id`` and write the comparison.

    Parameters
    ----------
    env_id : str
    policies : str or list of str
        ``expert,zero,random,PATH.zip`` (see :mod:`swarm_env.rl.policies`).
    out : path
        Folder for ``comparison.md``, ``comparison.csv``, ``episodes.csv``,
        ``rollouts.npz``, ``errors.png`` (and ``transfer.csv``).
    episodes : int
        Episodes per policy; episode k resets with ``seed + k``.
    seed : int
    steps : int, optional
        Episode length (default the registered 1800 steps = 30 s).
    action_mode : {"virtual", "residual"}, optional
        Mode of ``zero``/``random``/``expert``; a model must have been trained with it.
    env_kwargs : mapping, optional
        ``gymnasium.make`` keywords of the evaluation env.
    transfer : bool
        Also run each model trained on another env id on its training env (same
        seeds and steps) and tabulate what it loses here (with the expert on both).
    success : SuccessCriteria
    progress : bool
        tqdm progress bar over episodes.
    plot : bool
        Write ``errors.png``.

    Returns
    -------
    CompareResult

    Raises
    ------
    ValueError, FileNotFoundError
        Bad arguments, unknown policies, a missing model file, or a model whose action
        mode or spaces do not fit the env (before any episode runs).
    """
    from tqdm.auto import tqdm

    from swarm_env.rl.config import check_env_id

    check_env_id(env_id)
    episodes = positive_int("episodes", episodes, 1)
    seed = positive_int("seed", seed, 0)
    if steps is not None:
        steps = positive_int("steps", steps, 1)
    specs = parse_policies(policies, action_mode)
    runner = _Runner(env_id, env_kwargs or {}, steps, success)
    seeds = [seed + k for k in range(episodes)]
    t0 = time.perf_counter()
    records: dict[str, list[EpisodeRecord]] = {}
    transfer_records: dict[str, list[EpisodeRecord]] = {}
    try:
        agents = {s.label: make_agent(s) for s in specs}
        for s in specs:  # spaces and action modes before any episode
            agents[s.label].start(runner.env(s.action_mode), seed)
        sources = {
            s.meta["env_id"]: s.meta.get("env_kwargs") or {}
            for s in specs
            if transfer and s.kind == "model" and s.meta["env_id"] != env_id
        }
        transferred = [s for s in specs if s.kind == "model" and s.meta["env_id"] in sources]
        total = episodes * (len(specs) + len(sources) + len(transferred))
        task = runner.env(specs[0].action_mode).unwrapped.task
        targets = (task.temperature_target, task.potential_target)
        with tqdm(total=total, desc="compare", disable=not progress) as bar:
            for s in specs:
                records[s.label] = runner.run(s, agents[s.label], seeds, bar)
            _check_pairing(records)
            for src_id, kwargs in sources.items():
                src = _Runner(src_id, kwargs, steps, success)
                try:
                    expert = PolicySpec("expert", "expert", "residual")
                    transfer_records[f"expert [{src_id}]"] = src.run(
                        expert, make_agent(expert), seeds, bar
                    )
                    for s in specs:
                        if s.kind == "model" and s.meta["env_id"] == src_id:
                            transfer_records[f"{s.label} [{src_id}]"] = src.run(
                                s, agents[s.label], seeds, bar
                            )
                finally:
                    src.close()
    finally:
        runner.close()
    wall = time.perf_counter() - t0
    rows = [summarize(recs) for recs in records.values()]
    transfer_rows = _transfer_rows(records, transfer_records)
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = _write_outputs(
        out_dir,
        env_id,
        specs,
        rows,
        records,
        transfer_rows,
        transfer_records,
        {
            "episodes": episodes,
            "seed": seed,
            "steps": steps,
            "action_mode": action_mode,
            "env_kwargs": dict(env_kwargs or {}),
            "success": asdict(success),
            "wall_time_s": wall,
            "targets": {"temperature": targets[0], "potential": targets[1]},
        },
        plot,
    )
    return CompareResult(rows, records, transfer_rows, transfer_records, files, wall)


def _transfer_pairs(
    records: Mapping[str, list[EpisodeRecord]],
    transfer_records: Mapping[str, list[EpisodeRecord]],
) -> list[tuple[str, list[EpisodeRecord], list[EpisodeRecord] | None]]:
    """(policy, records on the source env, records here or None) per transferred policy."""
    out = []
    for key, recs in transfer_records.items():
        label = key.partition(" [")[0]
        here = records.get(label)
        if here is None and label == "expert":
            here = next((r for r in records.values() if r[0].policy == "expert"), None)
        out.append((label, recs, here))
    return out


def _transfer_rows(records, transfer_records) -> list[dict[str, Any]]:
    rows = []
    for label, src, here in _transfer_pairs(records, transfer_records):
        row = summarize(src)
        row.update(policy=label, role="source")
        rows.append(row)
        if here is not None:
            row = summarize(here)
            row.update(policy=label, role="target")
            rows.append(row)
    return rows


def _transfer_gap_table(records, transfer_records) -> str:
    """Target minus source per episode (same seeds: the same initial state on both envs)."""
    keys = [(k, lab) for k, lab, _ in METRICS if k not in ("steps",)]
    head = ["policy", "source → target"] + [f"Δ {lab}" for _, lab in keys]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, src, here in _transfer_pairs(records, transfer_records):
        if here is None:
            continue
        cells = [label, f"{src[0].env_id} → {here[0].env_id}"]
        for k, _ in keys:
            diff = [h.metrics[k] - s.metrics[k] for h, s in zip(here, src, strict=True)]
            cells.append(_fmt(*confidence_interval(diff)))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- outputs


def _fmt(mean: float, ci: float) -> str:
    if not math.isfinite(mean):
        return "-"
    text = f"{mean:.3g}"
    return text if not math.isfinite(ci) else f"{text} ± {ci:.2g}"


def _md_table(rows: Sequence[Mapping[str, Any]], first: Sequence[tuple[str, str]]) -> str:
    head = [lab for _, lab in first] + [lab for _, lab, _ in METRICS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [str(row[k]) for k, _ in first]
        cells += [_fmt(row[f"{k}_mean"], row[f"{k}_ci95"]) for k, _, _ in METRICS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _paired_table(records: Mapping[str, list[EpisodeRecord]]) -> str | None:
    """Per-episode differences to the expert (paired: same seeds), mean ± 95 % CI."""
    expert = next((k for k in records if records[k][0].policy.startswith("expert")), None)
    if expert is None or len(records) < 2:
        return None
    keys = [(k, lab) for k, lab, _ in METRICS if k != "steps"]
    head = ["policy"] + [lab for _, lab in keys]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, recs in records.items():
        if label == expert:
            continue
        cells = [label]
        for k, _ in keys:
            diff = [r.metrics[k] - e.metrics[k] for r, e in zip(recs, records[expert], strict=True)]
            cells.append(_fmt(*confidence_interval(diff)))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    keys = list(rows[0])
    for row in rows[1:]:
        keys += [k for k in row if k not in keys]
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _csv_value(row.get(k)) for k in keys})


def _csv_value(v: Any) -> Any:
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else "nan"
    return "" if v is None else v


def _episode_rows(records: Mapping[str, list[EpisodeRecord]], env_id: str | None = None) -> list:
    rows = []
    for recs in records.values():
        for r in recs:
            row = {
                "policy": r.policy,
                "env_id": env_id or r.env_id,
                "action_mode": r.action_mode,
                "episode": r.episode,
                "seed": r.seed,
            }
            row.update({k: r.metrics[k] for k, _, _ in METRICS})
            row["terminated"] = r.metrics["terminated"]
            row["termination"] = r.metrics["termination"] or ""
            rows.append(row)
    return rows


def _save_rollouts(path: Path, records: Mapping[str, list[EpisodeRecord]]) -> None:
    arrays: dict[str, np.ndarray] = {}
    labels = list(records)
    arrays["policies"] = np.array(labels)
    for i, recs in enumerate(records.values()):
        for r in recs:
            pre = f"p{i}_e{r.episode}_"
            arrays[pre + "obs0"] = r.obs0
            for k in (
                "t",
                "center_error",
                "temperature",
                "potential",
                "reward",
                "u_effort",
                "saturated",
                "infeasible",
                "collision",
            ):
                arrays[pre + k] = getattr(r, k)
            arrays[pre + "disturbance"] = r.disturbance.astype(np.float32)
    np.savez_compressed(path, **arrays)


def plot_errors(
    records: Mapping[str, list[EpisodeRecord]],
    path: str | Path,
    *,
    temperature_target: float,
    potential_target: float,
    title: str = "",
) -> Path:
    """Mean over episodes of the center, T and J errors against time, one line per policy.

    Episodes that terminated early drop out of the mean after their last step (so a
    line that goes on late may stand for a single surviving episode).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 8.5), sharex=True)
    panels = (
        ("|xbar - xbar_des| [m]", lambda r: r.center_error),
        ("|T - T_des|", lambda r: np.abs(r.temperature - temperature_target)),
        ("|J - J_des| [m²]", lambda r: np.abs(r.potential - potential_target)),
    )
    for label, recs in records.items():
        k = max(len(r.t) for r in recs)
        t = next(r.t for r in recs if len(r.t) == k)
        for ax, (_, series) in zip(axes, panels, strict=True):
            stack = np.full((len(recs), k), np.nan)
            for i, r in enumerate(recs):
                stack[i, : len(r.t)] = series(r)
            with np.errstate(all="ignore"):
                mean = np.nanmean(stack, axis=0)
            ax.plot(t, np.maximum(mean, 1e-6), label=label, lw=1.2)
    for ax, (ylabel, _) in zip(axes, panels, strict=True):
        ax.set_yscale("log")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    n = len(next(iter(records.values())))
    axes[0].set_title(title or f"errors, mean over {n} paired episodes")
    handles, labels = axes[0].get_legend_handles_labels()
    ncol = min(len(labels), 3)
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    rows = -(-len(labels) // ncol)
    fig.tight_layout(rect=(0, 0.03 * rows + 0.01, 1, 1))
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _write_outputs(
    out_dir, env_id, specs, rows, records, transfer_rows, transfer_records, args, plot
) -> dict[str, Path]:
    files: dict[str, Path] = {}
    files["comparison_csv"] = out_dir / "comparison.csv"
    _write_csv(files["comparison_csv"], rows)
    files["episodes_csv"] = out_dir / "episodes.csv"
    ep_rows = _episode_rows(records)
    if transfer_records:
        ep_rows += _episode_rows(transfer_records)
    _write_csv(files["episodes_csv"], ep_rows)
    files["rollouts"] = out_dir / "rollouts.npz"
    _save_rollouts(files["rollouts"], records)
    if transfer_rows:
        files["transfer_csv"] = out_dir / "transfer.csv"
        _write_csv(files["transfer_csv"], transfer_rows)
    if plot:
        n = len(next(iter(records.values())))
        files["errors_png"] = plot_errors(
            records,
            out_dir / "errors.png",
            temperature_target=args["targets"]["temperature"],
            potential_target=args["targets"]["potential"],
            title=f"{env_id}: errors, mean over {n} paired episodes",
        )
    md = [
        f"# Paired comparison on `{env_id}`",
        "",
        f"{args['episodes']} episodes per policy; episode k resets with seed {args['seed']} + k "
        f"for every policy; {args['steps'] or 'registered (1800)'} steps per episode. "
        f"Entries: mean ± half-width of the 95 % Student-t confidence interval over episodes.",
        "",
        _md_table(rows, [("policy", "policy"), ("action_mode", "mode")]),
        "",
        "Metrics: return = sum of env rewards; center RMSE over the second half; T err, J err = "
        "max |T - T_des|, max |J - J_des| over the last quarter; effort = ∫ Σ|u|² dt; "
        "sat./infeas. steps = steps with an active force bound / a missed B u = nu; success = "
        f"no termination and center RMSE ≤ {args['success']['center_rmse']} m, "
        f"T err ≤ {args['success']['temperature_fraction']} T_des, "
        f"J err ≤ {args['success']['potential_fraction']} J_des.",
    ]
    paired = _paired_table(records)
    if paired:
        md += [
            "",
            "## Paired difference to the expert (policy − expert, same episodes)",
            "",
            paired,
        ]
    if transfer_rows:
        md += [
            "",
            "## Transfer",
            "",
            "Models trained on another env, run on their training env (source) and here "
            "(target) with the same seeds and episode length; the expert on both for "
            "reference. Episode k starts from the same initial state on both envs.",
            "",
            _md_table(transfer_rows, [("policy", "policy"), ("role", "role"), ("env_id", "env")]),
            "",
            "What the transfer costs (target − source, paired by episode, mean ± 95 % CI):",
            "",
            _transfer_gap_table(records, transfer_records),
        ]
    md += ["", f"Wall time: {args['wall_time_s']:.1f} s.", ""]
    files["comparison_md"] = out_dir / "comparison.md"
    files["comparison_md"].write_text("\n".join(md))
    files["compare_json"] = out_dir / "compare.json"
    files["compare_json"].write_text(
        json.dumps(
            {
                "env_id": env_id,
                "policies": [
                    {
                        "label": s.label,
                        "kind": s.kind,
                        "action_mode": s.action_mode,
                        "path": str(s.path) if s.path else None,
                    }
                    for s in specs
                ],
                **args,
            },
            indent=2,
        )
        + "\n"
    )
    return files
