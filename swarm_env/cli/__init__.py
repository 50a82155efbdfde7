"""The ``energetic-swarm`` command.

    energetic-swarm run regulation --out DIR      # Fig. 2
    energetic-swarm run wmr-circle --out DIR      # Figs. 3-4 with PyBullet robots and video
    energetic-swarm seeds wmr-circle --seeds 0-99 --out DIR   # distribution over seeds
    energetic-swarm seeds point-mass --members 300 --seeds 0-9 --out DIR
    energetic-swarm robustness --out DIR [--seeds 0-19] [--quick]   # faults, each alone
    energetic-swarm bench [allocation|model|robots|env|envelope|scale|all]
    energetic-swarm envelope | envelope-check             # Fig. 1, fits (37)/(40)
    energetic-swarm train | compare | grid | sbs-video    # RL baselines

The envelope and RL subcommands live in ``cli/envelope.py`` and ``cli/rl.py``; they
register their own parsers and import heavy libraries only when their command runs.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from swarm_env.cli import envelope as envelope_cli
from swarm_env.cli import rl as agents_cli
from swarm_env.cli.args import benchmarks_module, int_at_least, non_negative_float, positive_float
from swarm_env.errors import InvalidValueError
from swarm_env.validation import integer

__all__ = ["main", "build_parser"]

SCENARIOS = ("regulation", "wmr-circle")


_positive_float = positive_float
_members = int_at_least(2, "need at least 2 members, got {val}")


#: Options of ``run`` that only the robot scenario reads, with their defaults.
_WMR_ONLY = {
    "allocation": "safe", "window": None, "kp": None, "kd": None, "tracker_hz": None,
    "no_video": False, "video_format": "mp4", "width": 480, "height": 360, "fps": 25,
    "camera": "follow", "sensor_noise": None, "actuation_delay": None, "friction_range": None,
    "mass_range": None, "fail": None, "randomize": False, "fault_seed": None,
}  # fmt: skip


def _check_run_options(args: argparse.Namespace) -> None:
    """Refuse options the chosen scenario ignores, and check the video size and rate
    before any world is built."""
    if args.scenario == "regulation":
        given = [k for k, d in _WMR_ONLY.items() if getattr(args, k) != d]
        if given:
            names = ", ".join("--" + k.replace("_", "-") for k in given)
            raise InvalidValueError(
                f"{names} apply to wmr-circle only (regulation is the point-mass run of "
                "Fig. 2 with the unbounded pinv allocation and no video)"
            )
        return
    for name, low in (("width", 16), ("height", 16)):
        integer(f"--{name}", getattr(args, name), low)
    integer("--fps", args.fps, 1, 60)


def _cmd_run(args: argparse.Namespace) -> int:
    _check_run_options(args)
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
        from swarm_env.studies.wmr_circle import run_wmr_circle

        video = None if args.no_video else args.video_format
        result = run_wmr_circle(
            _wmr_config(args),
            args.out,
            video=video,
            width=args.width,
            height=args.height,
            fps=args.fps,
            camera=args.camera,
            progress=not args.quiet,
        )
        keys = (
            "center_rmse_steady",
            "temperature_steady_error",
            "potential_steady_error",
            "robot_tracking_rmse",
            "robot_tracking_max",
            "min_robot_distance",
            "robot_collisions",
            "max_abs_u_transient",
            "max_abs_u_steady",
            "allocation_infeasible_steps",
            "allocation_overridden_steps",
            "wheel_saturation_steps",
            "realtime_factor",
            "video",
        )
    summary = {k: result.metrics.get(k) for k in keys}
    print(json.dumps(summary, indent=2))
    for name, path in result.files.items():
        print(f"wrote {name}: {path}")
    return 0


#: Options of ``run`` and ``seeds`` that become :meth:`WmrConfig.with_settings` settings.
_SETTINGS = ("members", "duration", "window", "kp", "kd", "tracker_hz")


#: Fault options of ``run`` and ``seeds`` and the settings they become.
_FAULTS = {
    "sensor_noise": "sensor_noise", "actuation_delay": "actuation_delay",
    "friction_range": "friction_range", "mass_range": "mass_range", "fail": "robot_failure",
    "fault_seed": "fault_seed",
}  # fmt: skip


def _settings(args: argparse.Namespace) -> dict:
    """The wmr-circle settings given on the command line (only those given)."""
    given = {k: getattr(args, k) for k in _SETTINGS if getattr(args, k) is not None}
    if args.allocation != "safe":
        given["allocation"] = args.allocation
    given.update({v: getattr(args, k) for k, v in _FAULTS.items() if getattr(args, k) is not None})
    if args.randomize:
        given["domain_randomization"] = True
    return given


def _wmr_config(args: argparse.Namespace):
    from swarm_env.scenarios.wmr_circle import WmrConfig

    return WmrConfig(seed=args.seed).with_settings(**_settings(args))


def _cmd_seeds(args: argparse.Namespace) -> int:
    from swarm_env.studies.seeds import parse_seeds, run_seeds

    settings = _settings(args)
    sweep = run_seeds(
        args.scenario,
        parse_seeds(args.seeds),
        args.out,
        settings=settings,
        workers=args.workers,
        ray=args.ray,
        address=args.address,
        progress=not args.quiet,
    )
    report = sweep.report
    print(
        f"{len(report.done)} seeds run, {len(report.skipped)} loaded, "
        f"{len(report.failed)} failed ({report.wall_time_s:.0f} s)"
    )
    if sweep.files:
        print(Path(sweep.files["summary_md"]).read_text())
        for name, path in sweep.files.items():
            print(f"wrote {name}: {path}")
    for key, err in report.errors.items():
        print(f"failed {key}: {err}", file=sys.stderr)
    return 0 if report.ok else 1


def _cmd_robustness(args: argparse.Namespace) -> int:
    from swarm_env.studies.robustness import QUICK, run_robustness
    from swarm_env.studies.seeds import parse_seeds

    default = QUICK[2] if args.quick else "0-19"
    seeds = parse_seeds(args.seeds if args.seeds is not None else default)
    faults = None if args.faults is None else [f.strip() for f in args.faults.split(",")]
    study = run_robustness(
        args.out, seeds, faults=faults, quick=args.quick, duration=args.duration,
        workers=args.workers, ray=args.ray, address=args.address, progress=not args.quiet,
    )  # fmt: skip
    report = study.report
    print(
        f"{len(report.done)} runs done, {len(report.skipped)} loaded, "
        f"{len(report.failed)} failed ({report.wall_time_s:.0f} s)"
    )
    if study.files:
        print(Path(study.files["summary_md"]).read_text())
        for name, path in study.files.items():
            print(f"wrote {name}: {path}")
    for key, err in report.errors.items():
        print(f"failed {key}: {err}", file=sys.stderr)
    return 0 if report.ok else 1


def _add_loop_options(parser: argparse.ArgumentParser) -> None:
    """Options of the two-loop scheme and the allocation (wmr-circle)."""
    parser.add_argument(
        "--window",
        type=_positive_float,
        default=None,
        help="T_swarm, s: the model runs ahead of the robots this long (a whole number of "
        "control periods; default 0.05)",
    )
    parser.add_argument("--kp", type=_positive_float, default=None, help="DFL gain Kp, 1/s^2")
    parser.add_argument("--kd", type=_positive_float, default=None, help="DFL gain Kd, 1/s")
    parser.add_argument(
        "--tracker-hz",
        type=int_at_least(1),
        default=None,
        help="DFL tracker rate, Hz (a multiple of 60 dividing 240; default 240)",
    )
    parser.add_argument(
        "--allocation",
        choices=("safe", "plain"),
        default="safe",
        help="safe: pairwise barriers and acceleration limits in the QP (default); "
        "plain: the paper's bounded allocation (33) alone",
    )


def _add_fault_options(parser: argparse.ArgumentParser) -> None:
    """Faults of the robots (wmr-circle; ``docs/robustness.md``)."""
    group = parser.add_argument_group("faults (wmr-circle; docs/robustness.md)")
    group.add_argument(
        "--sensor-noise", type=non_negative_float, default=None, metavar="SIGMA",
        help="Gaussian noise of SIGMA m on measured positions and SIGMA m/s on velocities",
    )  # fmt: skip
    group.add_argument(
        "--actuation-delay", type=int_at_least(0), default=None, metavar="K",
        help="wheel commands reach the motors K physics steps (K/240 s) late",
    )  # fmt: skip
    group.add_argument(
        "--friction-range", default=None, metavar="LO,HI",
        help="per-robot tyre friction factors drawn uniformly in [LO, HI] at reset",
    )  # fmt: skip
    group.add_argument(
        "--mass-range", default=None, metavar="LO,HI",
        help="per-robot mass (and inertia) factors drawn uniformly in [LO, HI] at reset",
    )  # fmt: skip
    group.add_argument(
        "--fail", action="append", default=None, metavar="I@T",
        help="robot I stops at T s (motors off) and stays as an obstacle; repeatable",
    )  # fmt: skip
    group.add_argument(
        "--randomize", action="store_true",
        help="domain randomisation: noise, delay, friction and mass drawn per episode from "
        "the documented preset (options given explicitly keep their values)",
    )  # fmt: skip
    group.add_argument(
        "--fault-seed", type=int_at_least(0), default=None,
        help="seed of the faults' own random stream (default: the run's seed)",
    )  # fmt: skip


def _cmd_bench(args: argparse.Namespace) -> int:
    run_benchmarks = benchmarks_module().run_benchmarks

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
    run.add_argument(
        "--camera",
        choices=("follow", "overview"),
        default="follow",
        help="video camera: oblique view following the swarm, or top-down overview",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_loop_options(run)
    _add_fault_options(run)
    run.set_defaults(func=_cmd_run)

    seeds = sub.add_parser(
        "seeds", help="run a scenario over a seed range (resumable) and summarise the metrics"
    )
    seeds.add_argument(
        "scenario", choices=("wmr-circle", "point-mass"),
        help="the robot run, or its task on the swarm model alone (large M)",
    )  # fmt: skip
    seeds.add_argument("--seeds", default="0-99", help="e.g. 0-99 or 0-9,20 (default 0-99)")
    seeds.add_argument("--out", required=True, help="sweep folder (created; resumes if present)")
    seeds.add_argument("--duration", type=_positive_float, default=None, help="simulated seconds")
    seeds.add_argument("--workers", type=int_at_least(1), default=None, help="processes")
    seeds.add_argument("--ray", action="store_true", help="run on Ray instead of processes")
    seeds.add_argument("--address", default=None, help="Ray cluster address (with --ray)")
    seeds.add_argument("--quiet", action="store_true", help="no progress bar")
    seeds.add_argument(
        "--members", type=_members, default=None,
        help="robots (default 6); the task is posed per member, as for run",
    )  # fmt: skip
    _add_loop_options(seeds)
    _add_fault_options(seeds)
    seeds.set_defaults(func=_cmd_seeds)

    rob = sub.add_parser(
        "robustness",
        help="wmr-circle under each fault alone, over levels and seeds (resumable): CSV, "
        "summary and one plot per fault",
    )  # fmt: skip
    rob.add_argument("--out", required=True, help="study folder (created; resumes if present)")
    rob.add_argument("--seeds", default=None, help="e.g. 0-19 (default 0-19; --quick: 0)")
    rob.add_argument(
        "--faults", default=None,
        help="comma-separated subset of sensor_noise,actuation_delay,friction,mass,failure",
    )  # fmt: skip
    rob.add_argument(
        "--quick", action="store_true",
        help="a small version: 2 s runs, each fault off and at its harshest level",
    )  # fmt: skip
    rob.add_argument("--duration", type=_positive_float, default=None, help="simulated seconds")
    rob.add_argument("--workers", type=int_at_least(1), default=None, help="processes")
    rob.add_argument("--ray", action="store_true", help="run on Ray instead of processes")
    rob.add_argument("--address", default=None, help="Ray cluster address (with --ray)")
    rob.add_argument("--quiet", action="store_true", help="no progress bar")
    rob.set_defaults(func=_cmd_robustness)

    bench = sub.add_parser("bench", help="speed benchmarks, ratios measured in one run")
    bench.add_argument(
        "what", nargs="?", default="all",
        choices=("all", "allocation", "model", "robots", "env", "envelope", "scale"),
    )  # fmt: skip
    bench.add_argument("--quick", action="store_true", help="fewer repeats")
    bench.set_defaults(func=_cmd_bench)

    envelope_cli.register(sub)
    agents_cli.register(sub)
    return parser


#: Modules of the 'rl' extra: a command that needs one says so when it is missing.
_RL_MODULES = ("stable_baselines3", "torch", "tensorboard", "rich")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``energetic-swarm``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, TypeError, FileNotFoundError) as exc:
        print(f"energetic-swarm: error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        if exc.name not in _RL_MODULES:
            raise
        print(
            f"energetic-swarm: error: {args.command} needs {exc.name}, which comes with the "
            "'rl' extra: pip install 'swarm_env[rl]' (install torch==2.13.0 first for the "
            "CPU build)",
            file=sys.stderr,
        )
        return 2


if __name__ == "__main__":
    sys.exit(main())
