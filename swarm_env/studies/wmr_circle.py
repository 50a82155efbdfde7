"""``energetic-swarm run wmr-circle``: the six-robot run with its metrics, plots and video.

The reported outputs of the swarm (center, T, J) are measured on the robots, at each
control tick's start (series ``robot_center``, ``robot_temperature``,
``robot_potential``); the series ``temperature`` and ``potential`` are the swarm model's
at the state each tick acts on (the robots at a window's start, the model's members
inside it), whose errors are kept as ``model_*_steady_error``.  Tracking errors are the
distance between each robot and its member's planned path after every tracker step; pair
distances are taken at the same steps.
"""

from __future__ import annotations

import math
import time
import warnings
from collections import Counter
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from swarm_env.allocation.pinv import residual
from swarm_env.errors import EnvelopeWarning, SimulationError
from swarm_env.output.recording import Recorder, RunResult, swarm_metrics, write_json
from swarm_env.scenarios.wmr_circle import WmrConfig, build_two_loop
from swarm_env.validation import choice, integer

__all__ = ["VIDEO_FORMATS", "robot_outputs", "run_wmr_circle", "wmr_metrics"]

VIDEO_FORMATS = ("mp4", "gif")


def wmr_metrics(series: dict[str, np.ndarray], config: WmrConfig, body_radius: float) -> dict:
    """Metrics of a ``wmr-circle`` series (see ``docs/robots.md`` for each key).

    "steady" is after the bound switch (5 s) for forces and allocation counts, the last
    half of the run for the center and tracking errors and the last quarter for T and J
    (:func:`~swarm_env.output.recording.swarm_metrics`).
    """
    model = swarm_metrics(
        series,
        temperature_target=config.temperature_target,
        potential_target=config.potential_target,
    )
    if model.get("steps", 0) == 0:
        return model
    m = swarm_metrics(
        robot_outputs(series, config),
        temperature_target=config.temperature_target,
        potential_target=config.potential_target,
    )
    if "potential_target" in series:  # J_des retargeted after failures: per tick
        _retarget(m, series, config)
        _retarget(model, series, config)
    t = series["t"]
    half = t >= t[-1] / 2
    steady = t >= config.bounds.switch_time
    robot_center_err = np.linalg.norm(series["robot_center"] - series["center_ref"], axis=1)
    track = series["tracking_errors"]  # (K, S, N): robot vs planned member, every step
    mean, peak = (np.nanmean, np.nanmax) if np.isnan(track).any() else (np.mean, np.max)
    dist = series["min_robot_distance"]
    status = Counter(str(s) for s in series["status"])
    transient = ~steady
    m.update(
        center_rmse_steady=float(np.sqrt(np.mean(robot_center_err[half] ** 2))),
        max_abs_u_transient=float(np.max(series["max_abs_u"][transient]))
        if transient.any()
        else None,
        max_abs_u_steady=float(np.max(series["max_abs_u"][steady])) if steady.any() else None,
        allocation_infeasible_steps_steady=int(np.sum(~series["feasible"][steady])),
        allocation_overridden_steps=int(status.get("overridden", 0)),
        allocation_status_counts=dict(sorted(status.items())),
        max_allocation_residual=float(np.max(series["allocation_error"])),
        max_inequality_violation=float(np.max(series["inequality_violation"])),
        **_shortfall_metrics(series["shortfall"], steady),
        safety_steps=int(np.sum(series["safety_rows"] > 0)),
        model_temperature_steady_error=model["temperature_steady_error"],
        model_potential_steady_error=model["potential_steady_error"],
        potential_steady_error_relative=m.pop("_relative", None)
        or m["potential_steady_error"] / config.potential_target,
        robot_tracking_rmse=float(np.sqrt(mean(track[half] ** 2))),
        robot_tracking_max=float(peak(track[half])),
        min_robot_distance=float(np.min(dist)),
        robot_collisions=int(np.sum(dist < 2 * body_radius)),
        collision_distance=2 * body_radius,
        wheel_saturation_steps=int(np.sum(np.any(series["wheel_saturated"], axis=1))),
    )
    return m


def _retarget(m: dict, series: dict[str, np.ndarray], config: WmrConfig) -> None:
    """T and J errors over the last quarter against each tick's J_des (after a failure,
    the task posed for the robots still running), in place."""
    n = len(series["t"])
    start = min(n - 1, int(math.floor(n * 0.75)))
    target = series["potential_target"][start:]
    err = np.abs(series["potential"][start:] - target)
    m["potential_target"] = float(target[-1])
    m["potential_steady_error"] = float(err.max())
    m["_relative"] = float(np.max(err / target))
    temp = series["temperature"][start:]
    m["temperature_steady_error"] = float(np.max(np.abs(temp - config.temperature_target)))


def _shortfall_metrics(shortfall: np.ndarray, steady: np.ndarray) -> dict[str, float]:
    """Largest |B u - nu| of the center rows, the T row and the J row, over the run and
    after the bound switch: which rows the allocation relaxed, and by how much."""
    out = {}
    for name, cols in (("center", slice(0, -2)), ("temperature", -2), ("potential", -1)):
        part = shortfall[:, cols].reshape(len(shortfall), -1).max(axis=1)
        out[f"max_shortfall_{name}"] = float(part.max())
        out[f"max_shortfall_{name}_steady"] = float(part[steady].max()) if steady.any() else 0.0
    return out


class _Frames:
    """Video frames of a run: the camera preset, trails and overlay."""

    def __init__(self, config: WmrConfig, loop, camera: str, width: int, height: int, fps: int):
        self.config, self.loop, self.camera = config, loop, camera
        self.width, self.height = width, height
        self.trail: list[np.ndarray] = []
        self.tails: list[np.ndarray] = []
        self.tail_frames = int(1.5 * fps)  # each robot's last 1.5 s, in its colour
        angles = np.linspace(0, 2 * np.pi, 121)
        self.circle = np.array([config.reference.center(a)[0] for a in angles])[:, :2]
        self.view_radius = config.view_radius
        self.spread = 0.0  # follow camera's radius: grows at once, shrinks slowly

    def frame(self, tick, outputs: dict[str, float]) -> np.ndarray:
        from swarm_env.output.render import camera_preset, render_frame

        pos = tick.robots.position
        center = outputs["center"]
        self.trail.append(center)
        self.tails = (self.tails + [pos])[-self.tail_frames :]
        tails = np.array(self.tails)  # (F, N, 2)
        colors = self.loop.world.robot_colors
        reach = float(np.max(np.linalg.norm(pos - center, axis=1))) + 0.8
        self.spread = max(reach, 0.98 * self.spread)
        cam = camera_preset(
            self.camera,
            center=center,
            view_radius=self.view_radius,
            width=self.width,
            height=self.height,
            spread=self.spread,
        )
        ref = self.config.reference.center(tick.t)[0][:2]
        cfg = self.config
        return render_frame(
            self.loop.world,
            cam,
            overlay={
                "t": f"{tick.t:5.1f} s",
                "T": f"{outputs['T']:5.2f} (target {cfg.temperature_target:g})",
                "J": f"{outputs['J']:5.1f} (target {cfg.potential_target:g})",
                "max|u|": f"{np.max(np.abs(tick.step.u)):4.1f} N",
                "closest": f"{outputs['closest']:4.2f} m",
            },
            paths=[(self.circle, (150, 150, 150), 3), (np.array(self.trail), (0, 0, 0))]
            + [(tails[:, i], colors[i], 3) for i in range(len(colors))],
            markers=[(center, (0, 0, 0)), (ref, (255, 255, 255), "ring")],
            caption="grey: desired path  white ring: desired center  black: robots' center",
        )


def run_wmr_circle(
    config: WmrConfig,
    out: str | Path | None = None,
    *,
    video: str | None = "mp4",
    width: int = 480,
    height: int = 360,
    fps: int = 25,
    camera: str = "follow",
    progress: bool = False,
) -> RunResult:
    """Run ``wmr-circle``; write metrics, series, plots and (optionally) the video.

    Parameters
    ----------
    video : {"mp4", "gif"} or None
        Video format, or None for no video (faster; also when ``out`` is None).
    width, height : int
        Video resolution, pixels.
    fps : int
        Frames per simulated second (frames taken at the control tick closest
        after each frame time); at most the control rate.
    camera : {"follow", "overview"}
        Camera preset of the video (:data:`swarm_env.output.render.CAMERAS`).
    """
    from swarm_env.output.render import CAMERAS

    if video is not None:
        choice("video", video, VIDEO_FORMATS)
    integer("fps", fps, 1, config.loop.control_hz)
    choice("camera", camera, CAMERAS)
    rng = np.random.default_rng(config.seed)
    envelope = config.envelope()
    if envelope["outside_start"] or envelope["outside_target"]:
        warnings.warn(
            f"wmr-circle design point outside the operational envelope: B u = nu needs "
            f"|u| >= {envelope['min_bound_start']:.1f} N at the start (bound "
            f"{config.bounds.transient:g} N) and {envelope['min_bound_target']:.1f} N at the "
            f"targets (bound {config.bounds.steady:g} N); the allocation will relax it "
            "(safety rows stay hard), counted in allocation_status_counts",
            EnvelopeWarning,
            stacklevel=2,
        )
    loop = build_two_loop(config)
    out_dir = Path(out) if out is not None else None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    writer = frames = video_path = None
    if video is not None and out_dir is not None:
        from swarm_env.output.video import VideoWriter

        video_path = out_dir / f"wmr-circle.{video}"
        writer = VideoWriter(video_path, fps)
        frames = _Frames(config, loop, camera, width, height, fps)
    rec = Recorder()
    error = None
    ticks = int(round(config.duration * config.loop.control_hz))
    next_frame = 0.0
    wall0 = time.perf_counter()
    try:
        loop.reset(*config.initial_state(rng))
        retarget = bool(config.faults.failures)
        for _ in tqdm(range(ticks), desc="wmr-circle", disable=not progress, leave=False):
            tick = loop.tick()
            outputs = _record(rec, tick, loop.sim.model, config)
            if retarget:  # the task of the robots still running
                rec.add(potential_target=loop.sim.reference.sample(tick.t).potential,
                        running=len(tick.step.u))  # fmt: skip
            if writer is not None and tick.t + 1e-9 >= next_frame:
                next_frame += 1.0 / fps
                writer.append(frames.frame(tick, outputs))
    except Exception as exc:  # keep what finished, then report
        error = f"{type(exc).__name__}: {exc}"
    finally:
        if writer is not None:
            writer.close()
        body_radius = loop.world.robot.body_radius
        loop.world.close()
    wall = time.perf_counter() - wall0
    series = rec.arrays()
    metrics = wmr_metrics(series, config, body_radius)
    sim_time = len(rec) / config.loop.control_hz
    metrics.update(
        scenario="wmr-circle",
        sim_time_s=sim_time,
        wall_time_s=wall,
        realtime_factor=sim_time / wall if wall > 0 else None,
        seed=config.seed,
        error=error,
        envelope=envelope,
        video=str(video_path) if video_path is not None else None,
        camera=camera if video_path is not None else None,
        config=_config_dict(config),
    )
    if loop.episode is not None:  # the faults as drawn for this run
        metrics["faults"] = loop.episode.summary()
        active = loop.active
        metrics["running_robots"] = config.num_members if active is None else len(active)
    result = RunResult(metrics, series, error=error)
    if out_dir is not None:
        _write_outputs(result, rec, config, out_dir, video_path)
    if error is not None:
        raise SimulationError(f"wmr-circle run failed after {len(rec)} ticks: {error}")
    return result


def _record(rec: Recorder, tick, model, config: WmrConfig) -> dict[str, Any]:
    """One row of the series: the robots' outputs at the tick's start and the tick's data.

    Returns the robots' center, T, J and closest pair distance (for the video overlay).
    """
    step = tick.step
    robots = tick.robots
    u = step.u
    if tick.active is None:
        out = model.outputs(robots.position, robots.velocity)
    else:  # the swarm of the robots still running; a failed robot's member takes no force
        out = model.outputs(robots.position[tick.active], robots.velocity[tick.active])
        u = np.zeros((len(robots.heading), u.shape[1]))
        u[tick.active] = step.u
    model_out = step.evaluation.outputs
    closest = tick.closest  # every physics step of the tick
    rec.add(
        t=step.t,
        temperature=model_out.temperature,
        potential=model_out.potential,
        robot_temperature=out.temperature,
        robot_potential=out.potential,
        robot_center=out.center,
        center_ref=config.reference.center(step.t)[0],
        center_error=float(np.linalg.norm(step.control.center_error)),
        u=u,
        max_abs_u=float(np.max(np.abs(step.u))),
        nu=step.control.nu,
        sliding=step.control.sliding,
        in_layer=step.control.in_layer,
        feasible=step.allocation.feasible,
        status=step.allocation.status,
        residual=step.allocation.residual,
        # B u - nu recomputed here from what the model applied, not taken from the solver
        allocation_error=residual(step.evaluation.effectiveness, step.u.ravel(), step.control.nu),
        inequality_violation=step.allocation.inequality_violation,
        shortfall=np.abs(step.evaluation.effectiveness @ step.u.ravel() - step.control.nu),
        safety_rows=step.safety_rows,
        bound=math.nan if step.bound is None else step.bound,
        robot_xy=robots.position,
        member_xy=tick.member_position,
        tracking_errors=tick.tracking_errors,
        min_robot_distance=closest,
        wheel_saturated=tick.wheel_saturated,
        window_start=tick.window_start,
    )
    return {"center": out.center, "T": out.temperature, "J": out.potential, "closest": closest}


def _config_dict(config: WmrConfig) -> dict[str, Any]:
    nested = ("params", "gains", "disturbance", "bounds", "loop", "safety")
    return {
        **{k: v for k, v in asdict(config).items() if k not in nested},
        "disturbance": asdict(config.disturbance),
        "bounds": asdict(config.bounds),
        "loop": asdict(config.loop),
        "safety": None if config.safety is None else asdict(config.safety),
        "params": config.params.to_dict(),
        "gains": asdict(config.gains),
    }


def robot_outputs(series: dict[str, np.ndarray], config: WmrConfig) -> dict[str, np.ndarray]:
    """The robots' T and J beside their targets per tick (what ``outputs.png`` draws):
    J_des per tick where failures retarget it to the remaining members' share."""
    n = len(series["t"])
    out = dict(series, temperature=series["robot_temperature"])
    out["potential"] = series["robot_potential"]
    out["temperature_ref"] = np.full(n, config.temperature_target)
    out["potential_ref"] = np.asarray(
        series.get("potential_target", np.full(n, config.potential_target)), dtype=float
    )
    return out


def _write_outputs(result: RunResult, rec: Recorder, config: WmrConfig, out_dir: Path, video):
    from swarm_env.output.plots import plot_inputs, plot_outputs, plot_paths

    series = result.series
    write_json(out_dir / "metrics.json", result.metrics)
    rec.save(out_dir / "series.npz")
    result.files = {"metrics": str(out_dir / "metrics.json")}
    if len(rec):
        result.files["outputs_plot"] = str(
            plot_outputs(
                robot_outputs(series, config),
                out_dir / "outputs.png",
                title="wmr-circle: T and J (robots)",
            )
        )
        result.files["inputs_plot"] = str(
            plot_inputs(series, out_dir / "inputs.png", title="wmr-circle: member forces u")
        )
        # the last lap only: five overlaid laps hide the robot-member agreement
        lap = series["t"] >= series["t"][-1] - 2 * np.pi / abs(config.angular_rate)
        result.files["paths_plot"] = str(
            plot_paths(
                series["robot_xy"][lap],
                series["member_xy"][lap],
                series["center_ref"][lap],
                out_dir / "paths.png",
                title="wmr-circle, last lap: robots vs swarm-model members",
            )
        )
    if video is not None:
        result.files["video"] = str(video)
