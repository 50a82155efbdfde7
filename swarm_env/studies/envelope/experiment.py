"""One experiment, two measurements: the threshold at one operating point.

For every initial condition of a point (:func:`measure_initial_condition`):

experimental
    The smallest bound U for which the bounded-QP loop's steady window is feasible
    at U and at every larger bound tried (:mod:`.search`: from above, refined,
    verified).
exact
    The largest per-step LP value ``min_feasible_bound(B, nu)`` along *that* loop,
    the one at the experimental threshold: the instantaneous minimum bound of the
    states the bounded loop actually visits. It cannot exceed the experimental
    threshold (the QP is feasible exactly when the bound is at least the LP
    value), and it falls short of it only where the loop at a slightly smaller
    bound leaves this trajectory.

The unbounded pinv loop's LP maximum is reported as ``pinv_bound``: the
measurement of the first build, the start of the search and a lower reference.

:func:`regulation_point` and :func:`tracking_point` run every initial condition of
a point, verify each at the configured multiples of the point's statistic and
summarise (median and worst).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from swarm_env.core.model import SwarmModel
from swarm_env.core.references import Reference
from swarm_env.errors import SimulationError
from swarm_env.studies.envelope.config import EnvelopeConfig, TrackingConfig
from swarm_env.studies.envelope.mill import (
    initial_condition,
    regulation_reference,
    ring_estimate,
    tracking_reference,
)
from swarm_env.studies.envelope.runs import WindowLP, pinv_transient, qp_window
from swarm_env.studies.envelope.search import ThresholdSearch
from swarm_env.validation import positive_float

__all__ = [
    "measure_initial_condition",
    "point_statistic",
    "regulation_point",
    "tracking_point",
]


class _Measurement:
    """The search and the timings of one initial condition at one point."""

    def __init__(
        self, model: SwarmModel, reference: Reference, config: EnvelopeConfig, seed: int
    ) -> None:
        self.model, self.reference, self.config, self.seed = model, reference, config, seed
        self.qp_s = self.trial_s = self.lp_s = 0.0
        self.qp_steps = 0
        x0, v0 = initial_condition(config, seed)
        self.transient = pinv_transient(model, reference, config, x0, v0)
        self.sim_s = self.transient.window.sim_s
        self.search = ThresholdSearch(self._trial, rel_tol=config.rel_tol)

    def _trial(self, bound: float) -> tuple[bool, dict[str, Any]]:
        run = qp_window(self.model, self.reference, self.config, self.transient.snapshot, bound)
        self.qp_s += run.qp_s
        self.trial_s += run.sim_s
        self.qp_steps += run.steps
        info: dict[str, Any] = {"steps": run.steps, "first_infeasible_t": run.first_infeasible_t}
        if run.breakdown:
            info["breakdown"] = run.breakdown
        return run.feasible, info

    def search_threshold(self) -> None:
        """Pinv loop's LP maximum as the guess, then from above, refine, verify."""
        pinv = WindowLP(self.transient.window)
        pinv.samples(max(self.config.lp_stride * 4, 1))
        self.pinv_bound, _ = pinv.maximum()
        self.first_bound = pinv(0)
        self.lp_s += pinv.seconds
        self.pinv_lp_calls = len(pinv.values)
        # At U = max|u_pinv| the QP's bounds are inactive at every step: it returns
        # the pinv answer and the loop is the pinv loop, feasible.
        start = self.transient.window.max_abs_u * (1.0 + 1e-9)
        # Below the first step's LP value the first step is infeasible.
        self.search.from_above(start, self.pinv_bound, 0.999 * self.first_bound)
        self.search.refine()
        self.verified = self.search.verify()

    def verify(self, bounds: list[float]) -> bool:
        """Try the given bounds too; True when the threshold did not move."""
        before = self.search.threshold
        self.verified = self.search.verify(bounds) and self.verified
        return self.search.threshold == before

    def exact(self) -> dict[str, Any]:
        """The loop at the experimental threshold, recorded, and its per-step LP."""
        cfg = self.config
        thr = self.search.threshold
        run = qp_window(self.model, self.reference, cfg, self.transient.snapshot, thr, record=True)
        self.qp_s += run.qp_s
        self.trial_s += run.sim_s
        self.qp_steps += run.steps
        if not run.feasible:  # pragma: no cover - trials are deterministic
            raise SimulationError(f"the loop at the threshold {thr} N did not repeat as feasible")
        lp = WindowLP(run)
        samples = lp.samples(cfg.lp_stride)
        exact, arg = lp.maximum()
        self.lp_s += lp.seconds
        res = self.search.result()
        return {
            "seed": self.seed,
            "experimental": thr,
            "exact": exact,
            "rel_diff": (thr - exact) / thr,
            "exact_t": float(self.transient.snapshot[2] + arg * cfg.dt),
            "lower": res["lower"],
            "bracket_rel": res["bracket_rel"],
            "pinv_bound": self.pinv_bound,
            "pinv_max_u": self.transient.window.max_abs_u,
            "first_bound": self.first_bound,
            "median_bound": float(np.median(samples)),
            "q_bound": float(np.quantile(samples, cfg.quantile)),
            "min_distance": run.min_distance,
            "pinv_min_distance": self.transient.window.min_distance,
            "settled_fraction": run.settled_fraction,
            "reached": run.settled_fraction >= cfg.reach_fraction,
            "T_rel_error_max": run.T_rel_error_max,
            "J_rel_error_max": run.J_rel_error_max,
            "settle_time_s": self.transient.settle_time_s,
            "monotone": res["monotone"],
            "violations": res["violations"],
            "verified": self.verified,
            "trials": res["trials"],
            "lp_calls": len(lp.values) + self.pinv_lp_calls,
        }


def measure_initial_condition(
    reference: Reference, config: EnvelopeConfig, seed: int
) -> dict[str, Any]:
    """Experimental and exact threshold of one initial condition (no point verification).

    Parameters
    ----------
    reference : Reference
        T_des, J_des (and center) of the run.
    config : EnvelopeConfig
    seed : int
        Initial condition (:func:`~swarm_env.studies.envelope.mill.initial_condition`).

    Returns
    -------
    dict
        ``experimental`` and ``exact`` (N), ``rel_diff`` = (experimental - exact) /
        experimental, ``lower`` (largest infeasible bound), ``pinv_bound``, the
        per-step ``median_bound`` and ``q_bound`` along the loop, ``min_distance``
        (m), settling, ``monotone``, ``verified`` and every trial.
    """
    meas = _Measurement(SwarmModel(config.params), reference, config, seed)
    meas.search_threshold()
    return meas.exact()


def point_statistic(values: list[float], statistic: str) -> float:
    """``"worst"``: the largest value; ``"median"``: the median."""
    return float(max(values) if statistic == "worst" else np.median(values))


def _measure_point(reference: Reference, config: EnvelopeConfig) -> dict[str, Any]:
    """Every initial condition of a point, verified at multiples of the point statistic."""
    start, cpu = time.perf_counter(), time.process_time()
    model = SwarmModel(config.params)
    runs = [_Measurement(model, reference, config, seed) for seed in config.seeds]
    for meas in runs:
        meas.search_threshold()
    # Each initial condition must be feasible at the multiples of the statistic (the
    # bounds a design check at those margins simulates); a failure raises its
    # threshold and the statistic is recomputed.
    for _ in range(4):
        stat = point_statistic([m.search.threshold for m in runs], config.statistic)
        bounds = [f * stat for f in config.verify_factors]
        stable = [m.verify(bounds) for m in runs]
        if all(stable):
            break
    ics = [m.exact() for m in runs]
    stat = config.statistic
    exp = [ic["experimental"] for ic in ics]
    exact = [ic["exact"] for ic in ics]
    out: dict[str, Any] = {
        "statistic": stat,
        "experimental": point_statistic(exp, stat),
        "exact": point_statistic(exact, stat),
        "experimental_median": float(np.median(exp)),
        "experimental_worst": float(max(exp)),
        "exact_median": float(np.median(exact)),
        "exact_worst": float(max(exact)),
        "pinv_bound": point_statistic([ic["pinv_bound"] for ic in ics], stat),
        "median_bound": float(np.median([ic["median_bound"] for ic in ics])),
        "q_bound": point_statistic([ic["q_bound"] for ic in ics], stat),
        "max_rel_diff": float(max(ic["rel_diff"] for ic in ics)),
        "min_distance": float(min(ic["min_distance"] for ic in ics)),
        "settled_fraction": float(min(ic["settled_fraction"] for ic in ics)),
        "reached": all(ic["reached"] for ic in ics),
        "T_rel_error_max": float(max(ic["T_rel_error_max"] for ic in ics)),
        "J_rel_error_max": float(max(ic["J_rel_error_max"] for ic in ics)),
        "monotone": all(ic["monotone"] for ic in ics),
        "verified": all(ic["verified"] for ic in ics),
        "violations": int(sum(ic["violations"] for ic in ics)),
        "verify_bounds": [f * point_statistic(exp, stat) for f in config.verify_factors],
        "trials": int(sum(len(ic["trials"]) for ic in ics)),
        "ics": ics,
    }
    out["diff"] = out["experimental"] - out["exact"]
    out["rel_diff"] = out["diff"] / out["experimental"]
    out["agrees"] = abs(out["rel_diff"]) <= config.agreement_tol
    out.update(
        lp_calls=int(sum(ic["lp_calls"] for ic in ics)),
        lp_s=float(sum(m.lp_s for m in runs)),
        qp_s=float(sum(m.qp_s for m in runs)),
        qp_steps=int(sum(m.qp_steps for m in runs)),
        trial_s=float(sum(m.trial_s for m in runs)),
        sim_s=float(sum(m.sim_s for m in runs)),
        window_steps=config.window_steps,
    )
    out["total_s"] = time.perf_counter() - start
    # CPU seconds this process spent: below total_s when other work shares the cores
    out["process_s"] = time.process_time() - cpu
    return out


def regulation_point(t_des: float, j_des: float, config: EnvelopeConfig) -> dict[str, Any]:
    """Steady-state threshold at one operating point (T_des, J_des), every initial condition.

    Returns
    -------
    dict
        ``T``, ``J``; ``experimental`` and ``exact`` (N, the configured statistic over
        the initial conditions), their ``_median`` and ``_worst``, ``diff`` and
        ``rel_diff`` (experimental - exact, absolute and over experimental),
        ``agrees`` (within ``agreement_tol``), ``reached``, ``min_distance`` (m),
        ``monotone`` / ``verified`` / ``violations``, ``ring_estimate``, per-initial-
        condition results in ``ics`` and timings (s): ``sim_s`` (unbounded runs),
        ``trial_s`` (bounded trials, of which ``qp_s`` in the QP) and ``lp_s``.
    """
    t_des = positive_float("T", t_des)
    j_des = positive_float("J", j_des)
    out = {"T": t_des, "J": j_des, "ring_estimate": ring_estimate(t_des, j_des, config.params)}
    out.update(_measure_point(regulation_reference(t_des, j_des, config.params.dim), config))
    return out


def tracking_point(
    t0: float, j0: float, rate_t: float, rate_j: float, config: TrackingConfig
) -> dict[str, Any]:
    """Threshold for sinusoidal T_des, J_des around (T0, J0) at rates (rate_t, rate_j).

    The regressors of (40) are the offsets and the peak reference rates:
    ``T_rate = amplitude_t rate_t`` (peak T_des') and ``J_accel = amplitude_j
    rate_j^2`` (peak J_des''). Otherwise as :func:`regulation_point`.
    """
    t0 = positive_float("T0", t0)
    j0 = positive_float("J0", j0)
    rate_t = positive_float("rate_t (rad/s)", rate_t)
    rate_j = positive_float("rate_j (rad/s)", rate_j)
    out: dict[str, Any] = {
        "T0": t0,
        "J0": j0,
        "rate_t": rate_t,
        "rate_j": rate_j,
        "T_rate": config.amplitude_t * rate_t,
        "J_accel": config.amplitude_j * rate_j**2,
    }
    reference = tracking_reference(t0, j0, rate_t, rate_j, config)
    out.update(_measure_point(reference, config))
    return out


def _regulation_job(params: dict[str, Any]) -> dict[str, Any]:
    """Sweep job: one grid point (top-level so that it pickles)."""
    config = EnvelopeConfig.from_dict(params["config"])
    return regulation_point(params["T"], params["J"], config)


def _tracking_job(params: dict[str, Any]) -> dict[str, Any]:
    """Sweep job: one tracking case."""
    config = TrackingConfig.from_dict(params["config"])
    return tracking_point(params["T"], params["J"], params["rate_t"], params["rate_j"], config)
