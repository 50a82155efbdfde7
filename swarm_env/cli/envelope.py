"""``energetic-swarm envelope`` and ``energetic-swarm envelope-check``.

    energetic-swarm envelope --out DIR [--grid N] [--workers K] [--ray [--address A]]
                             [--members M] [--duration S] [--tol TOL] [--tracking ...]
    energetic-swarm envelope --bench [--grid N]        # 1 vs 2 workers, LP share
    energetic-swarm envelope-check --T 10 --J 12 --u-max 17 [--fit DIR/envelope.json]
                                   [--T-rate R --J-accel A] [--simulate]

The work is in :mod:`swarm_env.studies.envelope`; this module only parses and prints.
``envelope`` exits with 1 when a grid point failed; ``envelope-check`` exits with 0
when the point is inside the envelope (and, with ``--simulate``, the closed loop
stayed feasible), else 1.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

__all__ = ["register"]


def _float_range(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """Options shared by the sweep and the check's simulation."""
    p.add_argument("--members", type=int, default=None, help="number of members (default 6)")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds per run")
    p.add_argument("--dt", type=float, default=None, help="control period, s (default 0.0025)")
    p.add_argument(
        "--steady-fraction",
        type=float,
        default=None,
        help="steady window = last fraction of the run (default 0.3)",
    )
    p.add_argument("--seed", type=int, default=None, help="initial-state seed (default 0)")


def _config(args: argparse.Namespace, tracking: bool):
    from swarm_env.studies.envelope import EnvelopeConfig, TrackingConfig

    kwargs: dict[str, Any] = {}
    for name, attr in (
        ("num_members", "members"),
        ("duration", "duration"),
        ("dt", "dt"),
        ("steady_fraction", "steady_fraction"),
        ("seed", "seed"),
        ("grid", "grid"),
        ("tol", "tol"),
    ):
        val = getattr(args, attr, None)
        if val is not None:
            kwargs[name] = val
    for name in ("t_range", "j_range"):
        val = getattr(args, name, None)
        if val is not None:
            kwargs[name] = tuple(val)
    if getattr(args, "no_experimental", False):
        kwargs["experimental"] = False
    if tracking:
        for name in ("amplitude_t", "amplitude_j", "rate"):
            val = getattr(args, name, None)
            if val is not None:
                kwargs[name] = val
        return TrackingConfig(**kwargs)
    return EnvelopeConfig(**kwargs)


def _fmt(v: Any, nd: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def _print_regulation(s: dict[str, Any]) -> None:
    print(" T_des  J_des   exact  experim.    diff   q-bound  d_min(m)  settled reached")
    for p in s["points"]:
        print(
            f"{p['T']:6.2f} {p['J']:6.2f} {p['exact']:7.2f} {_fmt(p['experimental']):>9} "
            f"{_fmt(p['diff']):>7} {p['q_bound']:9.2f} {p['min_distance']:9.3f} "
            f"{_fmt(p['settled']):>8} {_fmt(p['reached']):>7}"
        )
    if "fit" in s:
        f, b, paper = s["fit"], s["bound"], s["paper"]
        print(
            f"fit (37), exact, {f['n']} reached points: u_sat_min ~ {f['c0']:.2f} "
            f"{f['c1']:+.3f} T {f['c2']:+.3f} J   (R^2 {f['r2']:.3f}, "
            f"max |residual| {f['max_residual']:.2f} N)"
        )
        print(
            f"conservative bound ({s['bound_covers']}): {b['c0']:.2f} {b['c1']:+.3f} T "
            f"{b['c2']:+.3f} J  (c0 raised by {b['shift']:.2f} N)"
        )
        print(
            f"paper: {paper['c0']:.2f} {paper['c1']:+.3f} T {paper['c2']:+.3f} J; signs "
            f"{'match' if s['signs']['matches_paper'] else 'DIFFER'}"
        )
    if "agreement" in s:
        a = s["agreement"]
        print(
            f"exact vs experimental: max |diff| {a['max_abs_diff']:.2f} N, median |diff| "
            f"{a['median_abs_diff']:.2f} N, mean diff {a['mean_diff']:+.2f} N, "
            f"{a['within_tol']}/{a['n']} within tol {a['tol']:g} N"
        )


def _print_tracking(s: dict[str, Any]) -> None:
    print(" T0     J0    max bound  q-bound  d_min(m)  settled reached")
    for p in s["points"]:
        print(
            f"{p['T0']:6.2f} {p['J0']:6.2f} {p['max_bound']:9.2f} {p['q_bound']:8.2f} "
            f"{p['min_distance']:9.3f} {_fmt(p['settled']):>8} {_fmt(p['reached']):>7}"
        )
    if "fit" in s:
        f, b = s["fit"], s["bound"]
        print(
            f"fit (40) over {f['n']} per-step samples: {f['c0']:.2f} {f['c1']:+.3f} T "
            f"{f['c2']:+.3f} J {f['c3']:+.3f} T' {f['c4']:+.3f} J''  (R^2 {f['r2']:.3f})"
        )
        print(f"conservative bound: c0 = {b['c0']:.2f} (raised by {b['shift']:.2f} N)")


def _cmd_envelope(args: argparse.Namespace) -> int:
    from swarm_env.studies.envelope import (
        bench_envelope,
        format_bench,
        run_envelope,
        run_tracking_envelope,
    )

    if args.address is not None and not args.ray:
        raise ValueError(f"--address {args.address} needs --ray")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    config = _config(args, args.tracking)
    out = Path(args.out)
    if args.bench:
        workers = tuple(args.bench_workers)
        if any(w < 1 for w in workers):
            raise ValueError(f"--bench-workers must all be >= 1, got {list(workers)}")
        result = bench_envelope(config, workers=workers, out=out / "bench", progress=not args.quiet)
        print(format_bench(result))
        (out / "bench").mkdir(parents=True, exist_ok=True)
        (out / "bench" / "bench.json").write_text(json.dumps(result, indent=1) + "\n")
        return 0
    run = run_tracking_envelope if args.tracking else run_envelope
    summary = run(
        config,
        out,
        workers=args.workers,
        ray=args.ray,
        address=args.address,
        progress=not args.quiet,
        fresh=args.fresh,
        plot=not args.no_plot,
    )
    (_print_tracking if args.tracking else _print_regulation)(summary)
    for what in ("unreached", "failed"):
        if summary.get(what):
            print(f"{what}: {json.dumps(summary[what])}")
    t = summary["timing"]
    print(
        f"{t['computed']} points computed, {t['loaded']} loaded from {out / 'results'}; "
        f"wall {t['wall_s']:.1f} s"
    )
    for name, path in summary["files"].items():
        print(f"wrote {name}: {path}")
    return 1 if summary["failed"] else 0


def _cmd_check(args: argparse.Namespace) -> int:
    from swarm_env.studies.envelope import check_design_point

    tracking = args.T_rate != 0.0 or args.J_accel != 0.0
    config = None
    if args.simulate:
        config = _config(args, tracking)
    res = check_design_point(
        args.T,
        args.J,
        args.u_max,
        t_rate=args.T_rate,
        j_accel=args.J_accel,
        fit=args.fit,
        simulate=args.simulate,
        config=config,
    )
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        b = res["bound"]
        terms = f"{b['c0']:.2f} {b['c1']:+.3f}*{res['T']:g} {b['c2']:+.3f}*{res['J']:g}"
        if tracking:
            terms += f" {b['c3']:+.3f}*{res['T_rate']:g} {b['c4']:+.3f}*{res['J_accel']:g}"
        source = args.fit or "built-in default-sweep bound"
        print(f"conservative bound ({source}): {terms} = {res['predicted']:.2f} N")
        verdict = "INSIDE" if res["inside"] else "OUTSIDE"
        print(
            f"u_max = {res['u_max']:g} N, margin = {res['margin']:+.2f} N -> {verdict} "
            "the envelope (38)"
        )
        if res["extrapolated"]:
            print("note: the point lies outside the fitted grid; the bound is extrapolated")
        if "simulation" in res:
            sim = res["simulation"]
            w0, w1 = sim["window_s"]
            state = "feasible" if sim["feasible"] else "INFEASIBLE"
            print(
                f"simulation (QP, |u| <= {res['u_max']:g} N over {w0:.2f}-{w1:.2f} s): "
                f"{state}, {sim['infeasible_steps']} infeasible steps of {sim['steps']}; "
                f"max |T - T_des| {100 * sim['T_rel_error_max']:.1f} %, "
                f"|J - J_des| {100 * sim['J_rel_error_max']:.1f} %"
            )
            if sim["feasible"] != res["inside"]:
                print(
                    "note: simulation and prediction disagree"
                    + (" (the bound is conservative)" if sim["feasible"] else "")
                )
    ok = res["inside"] and res.get("simulation", {}).get("feasible", True)
    return 0 if ok else 1


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``envelope`` and ``envelope-check`` subcommands to the CLI."""
    env = subparsers.add_parser(
        "envelope",
        help="operational envelope: minimum feasible actuator bound over (T, J) (Fig. 1)",
        description="Sweep the (T, J) grid, measure the steady-state minimum feasible bound "
        "(exact LP and QP bisection), fit (37) / (40) and write envelope.{csv,json,png}.",
    )
    env.add_argument("--out", default="out/envelope", help="output folder (resumable)")
    env.add_argument("--grid", type=int, default=None, help="N for an N x N grid (default 6)")
    env.add_argument(
        "--t-range",
        type=_float_range,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="T limits (default 5 20)",
    )
    env.add_argument(
        "--j-range",
        type=_float_range,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="J limits (default 5 20)",
    )
    env.add_argument("--tol", type=float, default=None, help="bisection tolerance, N (0.05)")
    env.add_argument("--no-experimental", action="store_true", help="skip the QP bisection")
    env.add_argument("--workers", type=int, default=None, help="processes (default all cores)")
    env.add_argument("--ray", action="store_true", help="run the grid on Ray")
    env.add_argument("--address", default=None, help="Ray cluster address (with --ray)")
    env.add_argument("--fresh", action="store_true", help="recompute stored points")
    env.add_argument("--no-plot", action="store_true", help="skip the PNG")
    env.add_argument("--quiet", action="store_true", help="no progress bar")
    env.add_argument("--tracking", action="store_true", help="sinusoidal references, fit (40)")
    env.add_argument("--amplitude-t", type=float, default=None, help="T_des amplitude (2)")
    env.add_argument("--amplitude-j", type=float, default=None, help="J_des amplitude (2)")
    env.add_argument("--rate", type=float, default=None, help="reference rate, rad/s (1)")
    env.add_argument("--bench", action="store_true", help="time the sweep with 1 and 2 workers")
    env.add_argument(
        "--bench-workers", type=int, nargs="+", default=[1, 2], help="worker counts to time"
    )
    _add_run_options(env)
    env.set_defaults(func=_cmd_envelope)

    chk = subparsers.add_parser(
        "envelope-check",
        help="is a design point (T, J, u_max) inside the envelope (38)?",
        description="Predict from the conservative fit whether c0 + c1 T + c2 J (+ c3 T' + "
        "c4 J'') <= u_max; optionally confirm with a bounded-QP closed loop.",
    )
    chk.add_argument("--T", type=float, required=True, help="temperature T_des")
    chk.add_argument("--J", type=float, required=True, help="potential J_des")
    chk.add_argument("--u-max", type=float, required=True, help="actuator bound, N")
    chk.add_argument("--T-rate", type=float, default=0.0, help="peak T_des' (tracking)")
    chk.add_argument("--J-accel", type=float, default=0.0, help="peak J_des'' (tracking)")
    chk.add_argument("--fit", default=None, help="envelope.json or tracking.json")
    chk.add_argument("--simulate", action="store_true", help="confirm with a closed-loop run")
    chk.add_argument("--json", action="store_true", help="print the result as JSON")
    _add_run_options(chk)
    chk.set_defaults(func=_cmd_check)
