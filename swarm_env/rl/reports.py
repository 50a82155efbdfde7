"""The files of a paired comparison: Markdown tables, CSVs, rollouts and the error plot."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.rl.plots import plot_errors
from swarm_env.rl.records import EpisodeRecord
from swarm_env.rl.statistics import METRICS, confidence_interval, summarize

__all__ = ["transfer_rows", "write_outputs"]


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


def transfer_rows(records, transfer_records) -> list[dict[str, Any]]:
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
        cells += [_fmt(row[k], row[f"{k}_ci95"]) for k, _, _ in METRICS]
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


def write_outputs(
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
