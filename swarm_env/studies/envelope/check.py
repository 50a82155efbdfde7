"""Design-point check: is (T, J, u_max) inside the envelope (38), and does it simulate?"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.core.model import SwarmModel
from swarm_env.errors import InvalidValueError, MissingFileError
from swarm_env.studies.envelope.config import EnvelopeConfig, TrackingConfig
from swarm_env.studies.envelope.fit import predict
from swarm_env.studies.envelope.mill import (
    initial_condition,
    regulation_reference,
    tracking_reference,
)
from swarm_env.studies.envelope.runs import pinv_transient, qp_window
from swarm_env.validation import number, positive_float

__all__ = [
    "DEFAULT_BOUND",
    "DEFAULT_FIT",
    "DEFAULT_TRACKING_BOUND",
    "DEFAULT_TRACKING_FIT",
    "check_design_point",
    "load_study",
]

#: Fit (37) and conservative plane (38) of the default sweep (docs/envelope.md);
#: used by :func:`check_design_point` without a study file.
DEFAULT_FIT: dict[str, float] = {"c0": 11.938, "c1": 0.8804, "c2": -0.8014}
DEFAULT_BOUND: dict[str, float] = {"c0": 16.659, "c1": 0.8804, "c2": -0.8014}

#: Fit (40) and its conservative version of the default tracking sweep.
DEFAULT_TRACKING_FIT: dict[str, float] = {
    "c0": 10.026,
    "c1": 0.8819,
    "c2": -0.8875,
    "c3": 1.0424,
    "c4": 0.2766,
}
DEFAULT_TRACKING_BOUND: dict[str, float] = {**DEFAULT_TRACKING_FIT, "c0": 13.928}


def load_study(study: str | Path | dict[str, Any] | None) -> dict[str, Any] | None:
    """``envelope.json`` / ``tracking.json`` as a dict (a dict is returned as given)."""
    if study is None or isinstance(study, dict):
        return study
    path = Path(study)
    if not path.is_file():
        raise MissingFileError(f"fit file {path} does not exist")
    return json.loads(path.read_text())


def _coefficients(
    data: dict[str, Any] | None, tracking: bool
) -> tuple[dict[str, float], dict[str, float] | None]:
    """(conservative plane, least-squares fit) of a study, or the built-in defaults."""
    need = ["c0", "c1", "c2", "c3", "c4"] if tracking else ["c0", "c1", "c2"]
    if data is None:
        if tracking:
            return dict(DEFAULT_TRACKING_BOUND), dict(DEFAULT_TRACKING_FIT)
        return dict(DEFAULT_BOUND), dict(DEFAULT_FIT)
    bound = data.get("bound", data)
    missing = [c for c in need if c not in bound]
    if missing:
        what = "a tracking study (tracking.json)" if tracking else "an envelope study"
        raise InvalidValueError(f"the fit lacks {missing}: T_rate/J_accel need {what}")
    fit = data.get("fit")
    fit = {c: float(fit[c]) for c in need} if isinstance(fit, dict) else None
    return {c: float(bound[c]) for c in need}, fit


def _interpolate(data: dict[str, Any] | None, t_des: float, j_des: float) -> float | None:
    """Bilinear interpolation of the measured thresholds of a regulation study."""
    if not data or data.get("study") != "regulation" or not data.get("points"):
        return None
    pts = data["points"]
    ts = sorted({p["T"] for p in pts})
    js = sorted({p["J"] for p in pts})
    if not (ts[0] <= t_des <= ts[-1] and js[0] <= j_des <= js[-1]):
        return None
    grid = np.full((len(ts), len(js)), np.nan)
    for p in pts:
        grid[ts.index(p["T"]), js.index(p["J"])] = p["experimental"]
    i = min(int(np.searchsorted(ts, t_des, side="right")) - 1, len(ts) - 2)
    k = min(int(np.searchsorted(js, j_des, side="right")) - 1, len(js) - 2)
    a = (t_des - ts[i]) / (ts[i + 1] - ts[i])
    b = (j_des - js[k]) / (js[k + 1] - js[k])
    cell = grid[i : i + 2, k : k + 2]
    if not np.all(np.isfinite(cell)):
        return None
    w = np.array([[(1 - a) * (1 - b), (1 - a) * b], [a * (1 - b), a * b]])
    return float(np.sum(w * cell))


def _simulation_config(
    data: dict[str, Any] | None, config: EnvelopeConfig | None, tracking: bool
) -> EnvelopeConfig:
    if config is not None:
        cfg = config
    elif data is not None and "config" in data:
        cls = TrackingConfig if data.get("study") == "tracking" else EnvelopeConfig
        cfg = cls.from_dict(data["config"])
    else:
        cfg = TrackingConfig() if tracking else EnvelopeConfig()
    if tracking and not isinstance(cfg, TrackingConfig):
        fields = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(EnvelopeConfig)}
        fields.update(
            duration=TrackingConfig.duration, steady_fraction=TrackingConfig.steady_fraction
        )
        cfg = TrackingConfig(**fields)
    return cfg


def _simulate(
    t_des: float, j_des: float, u_max: float, t_rate: float, j_accel: float, cfg: EnvelopeConfig
) -> dict[str, Any]:
    """The experimental protocol once per initial condition: pinv transient, QP window."""
    model = SwarmModel(cfg.params)
    if isinstance(cfg, TrackingConfig) and (t_rate or j_accel):
        rate_t, rate_j = cfg.rates[0]
        amp_t, amp_j = abs(t_rate) / rate_t, abs(j_accel) / rate_j**2
        if amp_t >= t_des or amp_j >= j_des:
            raise InvalidValueError(
                f"at rates ({rate_t}, {rate_j}) rad/s the peak rates need amplitudes T "
                f"{amp_t:.3g}, J {amp_j:.3g}, which must stay below T={t_des} and J={j_des}"
            )
        cfg = dataclasses.replace(cfg, amplitude_t=amp_t, amplitude_j=amp_j)
        reference = tracking_reference(t_des, j_des, rate_t, rate_j, cfg)
    else:
        reference = regulation_reference(t_des, j_des, cfg.params.dim)
    runs = []
    for seed in cfg.seeds:
        x0, v0 = initial_condition(cfg, seed)
        transient = pinv_transient(model, reference, cfg, x0, v0)
        run = qp_window(model, reference, cfg, transient.snapshot, u_max, stop_at_infeasible=False)
        runs.append({"seed": seed, **run.summary()})
    t0 = float(cfg.window_start * cfg.dt)
    return {
        "feasible": all(r["feasible"] for r in runs),
        "infeasible_steps": int(sum(r["infeasible_steps"] for r in runs)),
        "steps": int(sum(r["steps"] for r in runs)),
        "window_s": [t0, t0 + cfg.window_steps * cfg.dt],
        "initial_conditions": runs,
    }


def check_design_point(
    t_des: float,
    j_des: float,
    u_max: float,
    *,
    t_rate: float = 0.0,
    j_accel: float = 0.0,
    fit: str | Path | dict[str, Any] | None = None,
    simulate: bool = False,
    config: EnvelopeConfig | None = None,
) -> dict[str, Any]:
    """Is the design point inside the envelope (38): ``c0 + c1 T + c2 J (+ ...) <= u_max``?

    Parameters
    ----------
    t_des, j_des : float
        Operating point (> 0).
    u_max : float
        Actuator bound, N (> 0).
    t_rate, j_accel : float
        Peak T_des' and J_des'' of a tracking design; non-zero values use (40).
    fit : path or dict, optional
        ``envelope.json`` / ``tracking.json`` (or their content, or bare
        coefficients); default the built-in results of the default sweeps.
    simulate : bool
        Confirm in closed loop: for every initial condition of the study, pinv
        through the transient, then the bounded QP at ``U = u_max`` over the steady
        window (the protocol of the experimental threshold).
    config : EnvelopeConfig, optional
        Run settings of the simulation; default the study's (from ``fit``) or
        :class:`EnvelopeConfig` / :class:`TrackingConfig`.

    Returns
    -------
    dict
        ``inside_bound`` (``u_max`` at or above the conservative plane), ``bound``
        (the plane's value, N), ``margin`` (``u_max - bound``, N), ``threshold``
        (the least-squares estimate of u_sat_min, N), ``threshold_margin``,
        ``grid_threshold`` (the measured thresholds interpolated, when the point
        lies in a regulation study's grid), ``extrapolated`` and, with
        ``simulate``, ``simulated_feasible`` and the per-initial-condition
        ``simulation``.
    """
    t_des = positive_float("T", t_des)
    j_des = positive_float("J", j_des)
    u_max = positive_float("u_max (N)", u_max)
    t_rate = number("T_rate", t_rate)
    j_accel = number("J_accel", j_accel)
    tracking = t_rate != 0.0 or j_accel != 0.0
    data = load_study(fit)
    plane, lsq = _coefficients(data, tracking)
    x = np.array([t_des, j_des, abs(t_rate), abs(j_accel)] if tracking else [t_des, j_des])
    bound = float(predict(plane, x)[0])
    threshold = float(predict(lsq, x)[0]) if lsq is not None else None
    grid = _interpolate(data, t_des, j_des) if not tracking else None
    cfg = _simulation_config(data, config, tracking)
    extrapolated = not (
        cfg.t_range[0] <= t_des <= cfg.t_range[1] and cfg.j_range[0] <= j_des <= cfg.j_range[1]
    )
    out: dict[str, Any] = {
        "T": t_des,
        "J": j_des,
        "T_rate": t_rate,
        "J_accel": j_accel,
        "u_max": u_max,
        "coefficients": plane,
        "bound": bound,
        "margin": u_max - bound,
        "inside_bound": bool(u_max >= bound),
        "threshold": threshold if threshold is not None else grid,
        "threshold_margin": None,
        "grid_threshold": grid,
        "extrapolated": extrapolated,
    }
    if out["threshold"] is not None:
        out["threshold_margin"] = u_max - out["threshold"]
    if simulate:
        sim = _simulate(t_des, j_des, u_max, t_rate, j_accel, cfg)
        out["simulated_feasible"] = bool(sim["feasible"])
        out["simulation"] = sim
    return out
