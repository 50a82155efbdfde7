"""``energetic-swarm envelope`` and ``energetic-swarm envelope-check``.

    energetic-swarm envelope --out DIR [--grid N] [--ics K] [--workers W] [--ray [--address A]]
                             [--members M] [--duration S] [--rel-tol R] [--tracking ...]
    energetic-swarm envelope --bench [--grid 4] [--ics 2]   # 1 vs 2 workers, LP/QP shares
    energetic-swarm envelope-check --T 10 --J 12 --u-max 17 [--fit DIR/envelope.json]
                                   [--T-rate R --J-accel A] [--simulate] [--json]

The work is in :mod:`swarm_env.studies.envelope`; this module parses and prints. The
benchmark lives in the checkout's ``benchmarks/envelope.py``. ``envelope`` exits with 1
when a grid point failed; ``envelope-check`` exits with 0 when the point is inside the
envelope (and, with ``--simulate``, every initial condition stayed feasible), else 1.
"""

from __future__ import annotations

import argparse
import importlib
import json
from pathlib import Path
from typing import Any

from swarm_env.cli.args import benchmarks_module, int_at_least, positive_float
from swarm_env.errors import InvalidValueError

__all__ = ["register"]

_RUN_OPTIONS = {
    "num_members": "members",
    "duration": "duration",
    "dt": "dt",
    "steady_fraction": "steady_fraction",
    "seed": "seed",
    "initial_conditions": "ics",
    "statistic": "statistic",
}


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """Options shared by the sweep and the check's simulation (validated by the config)."""
    p.add_argument("--members", type=int, default=None, help="number of members (default 4)")
    p.add_argument("--duration", type=_number, default=None, help="simulated seconds per run")
    p.add_argument("--dt", type=_number, default=None, help="control period, s (default 0.005)")
    p.add_argument(
        "--steady-fraction",
        type=_number,
        default=None,
        help="steady window = last fraction of the run (default 0.4)",
    )
    p.add_argument("--seed", type=int, default=None, help="first initial-condition seed (0)")
    p.add_argument("--ics", type=int, default=None, help="initial conditions per point (5)")
    p.add_argument(
        "--statistic",
        default=None,
        help="statistic over the initial conditions: worst (default) or median",
    )


def _config(args: argparse.Namespace, tracking: bool, base: dict[str, Any] | None = None):
    from swarm_env.studies.envelope import EnvelopeConfig, TrackingConfig

    cls = TrackingConfig if tracking else EnvelopeConfig
    kwargs: dict[str, Any] = {}
    for name, attr in {**_RUN_OPTIONS, "grid": "grid", "rel_tol": "rel_tol"}.items():
        val = getattr(args, attr, None)
        if val is not None:
            kwargs[name] = val
    for name in ("t_range", "j_range"):
        val = getattr(args, name, None)
        if val is not None:
            kwargs[name] = tuple(val)
    if tracking:
        for name in ("amplitude_t", "amplitude_j"):
            val = getattr(args, name, None)
            if val is not None:
                kwargs[name] = val
        if getattr(args, "rates", None) is not None:
            vals = args.rates
            if len(vals) % 2:
                raise InvalidValueError(
                    f"--rates takes pairs RATE_T RATE_J, got {len(vals)} numbers"
                )
            kwargs["rates"] = tuple(zip(vals[::2], vals[1::2], strict=True))
    if base is not None:
        return cls.from_dict({**base, **kwargs})
    return cls(**kwargs)


def _fmt(v: Any, nd: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def _print_points(s: dict[str, Any], tracking: bool) -> None:
    head = " T0     J0   rates   " if tracking else " T_des  J_des "
    print(head + " experim.  exact  rel.diff  median  worst   d_min(m)  monotone reached")
    for p in s["points"]:
        if tracking:
            lead = f"{p['T0']:6.2f} {p['J0']:6.2f} {p['rate_t']:g},{p['rate_j']:g}  "
        else:
            lead = f"{p['T']:6.2f} {p['J']:6.2f} "
        print(
            lead + f"{p['experimental']:8.2f} {p['exact']:7.2f} {100 * p['rel_diff']:7.2f} % "
            f"{p['experimental_median']:7.2f} {p['experimental_worst']:6.2f} "
            f"{p['min_distance']:9.3f} {_fmt(p['monotone']):>8} {_fmt(p['reached']):>7}"
        )


def _print_summary(s: dict[str, Any], tracking: bool) -> None:
    _print_points(s, tracking)
    print(f"statistic over the initial conditions {s['initial_conditions']}: {s['statistic']}")
    if "fit" in s:
        f, b = s["fit"], s["bound"]
        terms = f"{f['c0']:.2f} {f['c1']:+.3f} T {f['c2']:+.3f} J"
        if tracking:
            terms += f" {f['c3']:+.3f} T' {f['c4']:+.3f} J''"
        eq = "(40)" if tracking else "(37)"
        print(
            f"fit {eq}, {f['n']} reached points: u_sat_min ~ {terms}   (R^2 {f['r2']:.3f}, "
            f"max |residual| {f['max_residual']:.2f} N)"
        )
        print(f"conservative bound: c0 = {b['c0']:.2f} (raised by {b['shift']:.2f} N)")
        if not tracking:
            paper = s["paper"]
            print(
                f"paper: {paper['c0']:.2f} {paper['c1']:+.3f} T {paper['c2']:+.3f} J; signs "
                f"{'match' if s['signs']['matches_paper'] else 'DIFFER'}"
            )
    if "agreement" in s:
        a, m = s["agreement"], s["monotonicity"]
        print(
            f"experimental vs exact: max |rel. diff| {100 * a['max_rel_diff']:.2f} % "
            f"(median {100 * a['median_rel_diff']:.2f} %), {a['within']}/{a['n']} points "
            f"within {100 * a['tol']:g} %"
        )
        print(
            f"monotone at {m['points_monotone']}/{m['n']} points ({m['violations']} "
            f"violations in {m['trials']} trials); closest pass {s['min_distance']:.3f} m"
        )


def _bench_module():
    """``benchmarks.envelope`` of the source checkout (the benchmarks are not installed)."""

    benchmarks_module()  # importable from a checkout, or says why not
    return importlib.import_module("benchmarks.envelope")


def _cmd_envelope(args: argparse.Namespace) -> int:
    from swarm_env.studies.envelope import run_envelope, run_tracking_envelope
    from swarm_env.studies.sweep import write_json_atomic

    if args.address is not None and not args.ray:
        raise InvalidValueError(f"--address {args.address} needs --ray")
    out = Path(args.out)
    if args.bench:
        # a small grid unless asked otherwise: the sweep runs once per worker count
        args.grid = 4 if args.grid is None else args.grid
        args.ics = 2 if args.ics is None else args.ics
    config = _config(args, args.tracking)
    if args.bench:
        bench = _bench_module()
        workers = tuple(args.bench_workers)
        result = bench.bench_envelope(
            config, workers=workers, out=out / "bench", progress=not args.quiet
        )
        print(bench.format_bench(result))
        path = write_json_atomic(out / "bench" / "bench.json", result)
        print(f"wrote bench: {path}")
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
    _print_summary(summary, args.tracking)
    for what in ("unreached", "failed"):
        if summary.get(what):
            print(f"{what}: {json.dumps(summary[what])}")
    t = summary["timing"]
    print(
        f"{t['computed']} points computed, {t['loaded']} loaded from {out / 'results'}; "
        f"wall {t['wall_s']:.1f} s; per-point CPU {t['cpu_s']:.1f} s = unbounded runs "
        f"{t['sim_s']:.1f} s + bounded trials {t['trial_s']:.1f} s (QP {t['qp_s']:.1f} s) "
        f"+ LP {t['lp_s']:.1f} s"
    )
    for name, path in summary["files"].items():
        print(f"wrote {name}: {path}")
    return 1 if summary["failed"] else 0


def _print_check(res: dict[str, Any], source: str) -> None:
    b = res["coefficients"]
    terms = f"{b['c0']:.2f} {b['c1']:+.3f}*{res['T']:g} {b['c2']:+.3f}*{res['J']:g}"
    if "c3" in b:
        terms += f" {b['c3']:+.3f}*{abs(res['T_rate']):g} {b['c4']:+.3f}*{abs(res['J_accel']):g}"
    print(f"conservative bound ({source}): {terms} = {res['bound']:.2f} N")
    if res["threshold"] is not None:
        grid = res["grid_threshold"]
        extra = f"; measured grid, interpolated: {grid:.2f} N" if grid is not None else ""
        print(f"threshold estimate (fit): {res['threshold']:.2f} N{extra}")
    verdict = "INSIDE" if res["inside_bound"] else "OUTSIDE"
    eq = "(40)" if "c3" in b else "(38)"
    print(
        f"u_max = {res['u_max']:g} N, margin = {res['margin']:+.2f} N -> {verdict} the bound {eq}"
    )
    if res["extrapolated"]:
        print("note: the point lies outside the fitted grid; the bound is extrapolated")
    if "simulation" in res:
        sim = res["simulation"]
        w0, w1 = sim["window_s"]
        state = "feasible" if sim["feasible"] else "INFEASIBLE"
        n = len(sim["initial_conditions"])
        runs = f"{n} initial condition{'s' if n > 1 else ''}"
        print(
            f"simulation (QP, |u| <= {res['u_max']:g} N over {w0:.2f}-{w1:.2f} s, {runs}): "
            f"{state}, {sim['infeasible_steps']} infeasible steps of {sim['steps']}"
        )
        if sim["feasible"] != res["inside_bound"]:
            print(
                "note: simulation and bound disagree"
                + (" (the bound is conservative)" if sim["feasible"] else "")
            )


def _cmd_check(args: argparse.Namespace) -> int:
    from swarm_env.studies.envelope import check_design_point, load_study

    tracking = args.T_rate != 0.0 or args.J_accel != 0.0
    data = load_study(args.fit)
    config = None
    if args.simulate:
        base = data.get("config") if isinstance(data, dict) else None
        # the study's own settings, with the options given on top
        kind = data.get("study") == "tracking" if base is not None else tracking
        config = _config(args, kind, base)
    res = check_design_point(
        args.T,
        args.J,
        args.u_max,
        t_rate=args.T_rate,
        j_accel=args.J_accel,
        fit=data,
        simulate=args.simulate,
        config=config,
    )
    if args.json:
        print(json.dumps(res))
    else:
        _print_check(res, args.fit or "built-in default-sweep bound")
    ok = res["inside_bound"] and res.get("simulated_feasible", True)
    return 0 if ok else 1


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``envelope`` and ``envelope-check`` subcommands to the CLI."""
    env = subparsers.add_parser(
        "envelope",
        help="operational envelope: minimum feasible actuator bound over (T, J) (Fig. 1)",
        description="Sweep the (T, J) grid, measure the steady-state threshold of the "
        "bounded-QP loop (experimental, from above and verified) and the LP along the "
        "same loop (exact) for several initial conditions, fit (37) / (40) and write "
        "envelope.{csv,json,png}.",
    )
    env.add_argument("--out", default="out/envelope", help="output folder (resumable)")
    env.add_argument("--grid", type=int, default=None, help="N for an N x N grid (default 6)")
    for name, what in (("t", "T"), ("j", "J")):
        env.add_argument(
            f"--{name}-range",
            type=_number,
            nargs=2,
            default=None,
            metavar=("LO", "HI"),
            help=f"{what} limits (default 5 20)",
        )
    env.add_argument(
        "--rel-tol", type=_number, default=None, help="relative refinement tolerance (0.005)"
    )
    env.add_argument(
        "--workers", type=int_at_least(1), default=None, help="processes (default all cores)"
    )
    env.add_argument("--ray", action="store_true", help="run the grid on Ray")
    env.add_argument("--address", default=None, help="Ray cluster address (with --ray)")
    env.add_argument("--fresh", action="store_true", help="recompute stored points")
    env.add_argument("--no-plot", action="store_true", help="skip the figures")
    env.add_argument("--quiet", action="store_true", help="no progress bar")
    env.add_argument("--tracking", action="store_true", help="sinusoidal references, fit (40)")
    env.add_argument("--amplitude-t", type=_number, default=None, help="T_des amplitude (2)")
    env.add_argument("--amplitude-j", type=_number, default=None, help="J_des amplitude (2)")
    env.add_argument(
        "--rates",
        type=positive_float,
        nargs="+",
        default=None,
        metavar="RATE",
        help="pairs RATE_T RATE_J of reference rates, rad/s (default 1 1 2 1 1 2)",
    )
    env.add_argument("--bench", action="store_true", help="time the sweep with 1 and 2 workers")
    env.add_argument(
        "--bench-workers",
        type=int_at_least(1),
        nargs="+",
        default=[1, 2],
        help="worker counts to time",
    )
    _add_run_options(env)
    env.set_defaults(func=_cmd_envelope)

    chk = subparsers.add_parser(
        "envelope-check",
        help="is a design point (T, J, u_max) inside the envelope (38)?",
        description="Compare u_max with the conservative plane c0 + c1 T + c2 J (+ c3 T' + "
        "c4 J''); optionally confirm with the bounded-QP closed loop from every initial "
        "condition of the study.",
    )
    chk.add_argument("--T", type=_number, required=True, help="temperature T_des")
    chk.add_argument("--J", type=_number, required=True, help="potential J_des")
    chk.add_argument("--u-max", type=_number, required=True, help="actuator bound, N")
    chk.add_argument("--T-rate", type=_number, default=0.0, help="peak T_des' (tracking)")
    chk.add_argument("--J-accel", type=_number, default=0.0, help="peak J_des'' (tracking)")
    chk.add_argument("--fit", default=None, help="envelope.json or tracking.json")
    chk.add_argument("--simulate", action="store_true", help="confirm with closed-loop runs")
    chk.add_argument("--json", action="store_true", help="print one JSON object")
    _add_run_options(chk)
    chk.set_defaults(func=_cmd_check)
