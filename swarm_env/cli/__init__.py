"""The ``energetic-swarm`` command.

    energetic-swarm run regulation --out DIR      # Fig. 2
    energetic-swarm run wmr-circle --out DIR      # Figs. 3-4 with PyBullet robots and video
    energetic-swarm bench [allocation|model|robots|env|all]
    energetic-swarm envelope | envelope-check             # Fig. 1, fits (37)/(40)
    energetic-swarm train | compare | grid | sbs-video    # RL baselines

Each subcommand lives in the module that owns the work (``envelope_cli``,
``agents.cli``); those register their own parsers and import heavy libraries only
when their command runs.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from swarm_env.cli import envelope as envelope_cli
from swarm_env.cli.args import int_at_least, positive_float
from swarm_env.rl import cli as agents_cli

__all__ = ["main", "build_parser"]

SCENARIOS = ("regulation", "wmr-circle")


_positive_float = positive_float
_members = int_at_least(2, "need at least 2 members, got {val}")


def _cmd_run(args: argparse.Namespace) -> int:
    if args.scenario == "regulation":
        from swarm_env.scenarios.regulation import RegulationConfig
        from swarm_env.studies.regulation import run_regulation

        kwargs = {"seed": args.seed}
        if args.duration is not None:
            kwargs["duration"] = args.duration
        if args.members is not None:
            kwargs["num_members"] = args.members
        result = run_regulation(RegulationConfig(**kwargs), args.out, progress=not args.quiet)
        keys = (
            "temperature_final",
            "temperature_steady_error",
            "potential_final",
            "potential_steady_error",
            "center_error_final",
            "max_abs_u",
            "steps",
            "wall_time_s",
        )
    else:
        from swarm_env.scenarios.wmr_circle import WmrConfig
        from swarm_env.studies.wmr_circle import run_wmr_circle

        kwargs = {"seed": args.seed}
        if args.duration is not None:
            kwargs["duration"] = args.duration
        if args.members is not None:
            kwargs["num_members"] = args.members
        video = None if args.no_video else args.video_format
        result = run_wmr_circle(
            WmrConfig(**kwargs),
            args.out,
            video=video,
            width=args.width,
            height=args.height,
            fps=args.fps,
            progress=not args.quiet,
        )
        keys = (
            "center_rmse_steady",
            "max_abs_u_steady",
            "max_abs_u",
            "allocation_infeasible_steps",
            "temperature_steady_error",
            "potential_steady_error",
            "robot_tracking_rmse",
            "robot_tracking_max",
            "min_robot_distance",
            "robot_collisions",
            "wheel_saturation_steps",
            "realtime_factor",
            "video",
        )
    summary = {k: result.metrics.get(k) for k in keys}
    print(json.dumps(summary, indent=2))
    for name, path in result.files.items():
        print(f"wrote {name}: {path}")
    return 0


def _benchmarks_module():
    """``benchmarks.run`` of the checkout this package was installed from (not installed)."""
    try:
        return importlib.import_module("benchmarks.run")
    except ImportError:
        pass
    for root in (Path.cwd(), Path(__file__).resolve().parents[2]):
        if (root / "benchmarks" / "run.py").is_file():
            sys.path.insert(0, str(root))
            return importlib.import_module("benchmarks.run")
    raise FileNotFoundError(
        "the benchmarks ship with the source checkout, not the installed package: run "
        "`energetic-swarm bench` (or `python -m benchmarks`) from a clone of the repository"
    )


def _cmd_bench(args: argparse.Namespace) -> int:
    run_benchmarks = _benchmarks_module().run_benchmarks

    print(run_benchmarks(args.what, quick=args.quick))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for tests and docs)."""
    parser = argparse.ArgumentParser(
        prog="energetic-swarm", description="Energetic swarm control: runs, benchmarks, RL."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run one of the paper's scenarios")
    run.add_argument("scenario", choices=SCENARIOS)
    run.add_argument("--out", default="out", help="output folder (created)")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--duration", type=_positive_float, default=None, help="simulated seconds")
    run.add_argument("--members", type=_members, default=None, help="number of members")
    run.add_argument("--no-video", action="store_true", help="skip the video (wmr-circle)")
    run.add_argument("--video-format", choices=("mp4", "gif"), default="mp4")
    run.add_argument("--width", type=int, default=480)
    run.add_argument("--height", type=int, default=360)
    run.add_argument("--fps", type=int, default=25, help="video frames per simulated second")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_cmd_run)

    bench = sub.add_parser("bench", help="speed benchmarks, ratios measured in one run")
    bench.add_argument(
        "what", nargs="?", default="all", choices=("all", "allocation", "model", "robots", "env")
    )
    bench.add_argument("--quick", action="store_true", help="fewer repeats")
    bench.set_defaults(func=_cmd_bench)

    envelope_cli.register(sub)
    agents_cli.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``energetic-swarm``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, TypeError, FileNotFoundError) as exc:
        print(f"energetic-swarm: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
