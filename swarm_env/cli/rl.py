"""``energetic-swarm train | compare | grid | sbs-video`` (the RL baselines).

    energetic-swarm train --algo ppo --env EnergeticSwarmPointMass-v0 --steps 200000 \\
        --seed 0 --out runs/ppo-pm [--action-mode virtual|residual] [--n-envs K] \\
        [--config FILE] [--hyperparams key=value ...] [--torch-threads N] [--quiet]
    energetic-swarm compare --env ID --policies expert,zero,random,PATH.zip \\
        --episodes N --seed S --out DIR [--steps K] [--action-mode M] [--no-transfer]
    energetic-swarm grid --algos ppo,sac --seeds 0,1 --action-modes virtual,residual \\
        --env ID --steps N --out DIR [--workers K] [--ray [--address ADDR]]
    energetic-swarm sbs-video --env ID --policy PATH.zip --seed S --out FILE.mp4 \\
        [--steps K] [--fps F]

The work is in :mod:`swarm_env.rl` (train, evaluate, grid, sbs); this module
parses and prints. stable-baselines3 and torch are imported inside the commands only.
Every argument is checked before any env runs or any network is built; errors are
``ValueError`` / ``FileNotFoundError`` subclasses, which ``energetic-swarm`` reports
as ``energetic-swarm: error: ...`` with exit status 2. ``grid`` exits with 1 when a
run failed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from swarm_env.cli.args import int_at_least
from swarm_env.errors import InvalidValueError

__all__ = ["register"]

_ENV_HELP = "env id: EnergeticSwarmPointMass-v0 or EnergeticSwarm-v0"


def _int_list(text: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}"
        ) from None


def _str_list(text: str) -> list[str]:
    return [v.strip() for v in text.split(",") if v.strip()]


_positive_int = int_at_least(1)
_nonneg_int = int_at_least(0)


# ----------------------------------------------------------------------------- commands


def _cmd_train(args: argparse.Namespace) -> int:
    from swarm_env.rl.config import parse_overrides
    from swarm_env.rl.train import build_config, train

    overrides = parse_overrides(args.hyperparams)
    # check everything before importing SB3 (a typo fails in milliseconds)
    build_config(
        args.algo,
        args.env,
        args.action_mode,
        config=args.config,
        n_envs=args.n_envs,
        hyperparams=overrides,
    )
    result = train(
        args.algo,
        args.env,
        args.out,
        steps=args.steps,
        seed=args.seed,
        action_mode=args.action_mode,
        n_envs=args.n_envs,
        config=args.config,
        hyperparams=overrides,
        progress=not args.quiet,
        torch_threads=args.torch_threads,
    )
    s = result.summary
    print(
        json.dumps(
            {
                k: s[k]
                for k in (
                    "algo",
                    "env_id",
                    "action_mode",
                    "seed",
                    "num_timesteps",
                    "n_envs",
                    "wall_time_s",
                    "best_mean_return",
                    "best_timestep",
                )
            },
            indent=2,
        )
    )
    print(f"wrote {result.out_dir}/: model.zip, best_model.zip, train.json, tb/, checkpoints/")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from swarm_env.rl.evaluate import compare

    result = compare(
        args.env,
        args.policies,
        args.out,
        episodes=args.episodes,
        seed=args.seed,
        steps=args.steps,
        action_mode=args.action_mode,
        env_kwargs={"domain_randomization": True} if args.randomize else None,
        transfer=not args.no_transfer,
        progress=not args.quiet,
    )
    print(Path(result.files["comparison_md"]).read_text())
    for name, path in result.files.items():
        print(f"wrote {name}: {path}")
    return 0


def _cmd_grid(args: argparse.Namespace) -> int:
    from swarm_env.rl.config import parse_overrides
    from swarm_env.rl.grid import run_grid

    if args.address is not None and not args.ray:
        raise InvalidValueError(f"--address {args.address!r} needs --ray")
    result = run_grid(
        args.algos,
        args.seeds,
        args.action_modes,
        args.env,
        args.out,
        steps=args.steps,
        n_envs=args.n_envs,
        config=args.config,
        hyperparams=parse_overrides(args.hyperparams),
        workers=args.workers,
        ray=args.ray,
        address=args.address,
        progress=not args.quiet,
    )
    print((Path(args.out) / "grid.md").read_text())
    rep = result.report
    print(f"done {len(rep.done)}, skipped {len(rep.skipped)}, failed {len(rep.failed)}")
    for key, err in rep.errors.items():
        print(f"FAILED {key}: {err} (traceback in {Path(args.out) / 'failed' / (key + '.json')})")
    return 1 if rep.failed else 0


def _cmd_sbs(args: argparse.Namespace) -> int:
    from swarm_env.rl.sbs import side_by_side_video

    res = side_by_side_video(
        args.env,
        args.policy,
        args.out,
        seed=args.seed,
        steps=args.steps,
        fps=args.fps,
        expert=args.expert,
    )
    print(
        f"wrote {res.path}: {res.frames} frames; steps {res.steps}; termination "
        f"{res.termination}; same first observation: {res.first_observations_equal}"
    )
    return 0


# ----------------------------------------------------------------------------- parser


def _add_train_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--config", default=None, help="YAML file replacing the packaged agents/<algo>.yml"
    )
    p.add_argument(
        "--hyperparams",
        nargs="+",
        default=None,
        metavar="KEY=VALUE",
        help="override config keys (values read as YAML), e.g. n_steps=256 gamma=0.98",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def register(subparsers: Any) -> None:
    """Add ``train``, ``compare``, ``grid`` and ``sbs-video`` to ``energetic-swarm``."""
    tr = subparsers.add_parser("train", help="train a PPO/SAC agent (stable-baselines3)")
    tr.add_argument("--algo", default="ppo", help="ppo (default) or sac")
    tr.add_argument("--env", default="EnergeticSwarmPointMass-v0", help=_ENV_HELP)
    tr.add_argument("--steps", type=_positive_int, default=None, help="env steps (config default)")
    tr.add_argument("--seed", type=_nonneg_int, default=0)
    tr.add_argument("--out", required=True, help="output folder")
    tr.add_argument("--action-mode", default="virtual", help="virtual (default) or residual")
    tr.add_argument("--n-envs", type=_positive_int, default=None, help="parallel envs")
    tr.add_argument("--torch-threads", type=_positive_int, default=None)
    _add_train_options(tr)
    tr.set_defaults(func=_cmd_train)

    cp = subparsers.add_parser("compare", help="paired evaluation of policies")
    cp.add_argument("--env", required=True, help=_ENV_HELP)
    cp.add_argument(
        "--policies",
        required=True,
        help=(
            "comma-separated: expert, zero, random, a shipped model (ppo-pointmass-virtual, "
            "ppo-pointmass-residual, ppo-robots-randomized-residual) or PATH.zip; "
            "NAME@MODE picks the action mode"
        ),
    )
    cp.add_argument("--episodes", type=_positive_int, default=10)
    cp.add_argument("--seed", type=_nonneg_int, default=0, help="episode k resets with seed + k")
    cp.add_argument("--out", required=True, help="output folder")
    cp.add_argument("--steps", type=_positive_int, default=None, help="steps per episode")
    cp.add_argument(
        "--action-mode", default=None, help="mode of expert/zero/random (models: their own)"
    )
    cp.add_argument("--no-transfer", action="store_true", help="skip the transfer rows")
    cp.add_argument(
        "--randomize",
        action="store_true",
        help="evaluate on the faults' preset drawn per episode (EnergeticSwarm-v0's "
        "domain_randomization; docs/robustness.md)",
    )
    cp.add_argument("--quiet", action="store_true", help="no progress bar")
    cp.set_defaults(func=_cmd_compare)

    gr = subparsers.add_parser("grid", help="train every (algo, seed, action mode) in parallel")
    gr.add_argument("--algos", type=_str_list, default=["ppo"])
    gr.add_argument("--seeds", type=_int_list, default=[0])
    gr.add_argument("--action-modes", type=_str_list, default=["virtual"])
    gr.add_argument("--env", default="EnergeticSwarmPointMass-v0", help=_ENV_HELP)
    gr.add_argument("--steps", type=_positive_int, default=None)
    gr.add_argument("--out", required=True, help="grid folder")
    gr.add_argument("--n-envs", type=_positive_int, default=1, help="envs per run (default 1)")
    gr.add_argument("--workers", type=_positive_int, default=None, help="default: all cores")
    gr.add_argument("--ray", action="store_true", help="run the jobs on Ray")
    gr.add_argument("--address", default=None, help="Ray cluster address (with --ray)")
    _add_train_options(gr)
    gr.set_defaults(func=_cmd_grid)

    sv = subparsers.add_parser("sbs-video", help="expert and agent side by side, same start")
    sv.add_argument("--env", required=True, help=_ENV_HELP)
    sv.add_argument(
        "--policy", required=True, help="PATH.zip, a shipped model name (or zero, random, ...)"
    )
    sv.add_argument("--expert", default="expert", help="left panel policy (default expert)")
    sv.add_argument("--seed", type=_nonneg_int, default=0)
    sv.add_argument("--out", required=True, help="FILE.mp4 or FILE.gif")
    sv.add_argument("--steps", type=_positive_int, default=None)
    sv.add_argument("--fps", type=_positive_int, default=20)
    sv.set_defaults(func=_cmd_sbs)
