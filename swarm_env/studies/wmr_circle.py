"""``energetic-swarm run wmr-circle``: the six-robot run with its metrics, plots and video."""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from swarm_env.output.recording import Recorder, RunResult, swarm_metrics, write_json
from swarm_env.scenarios.wmr_circle import WmrConfig, build_two_loop

__all__ = ["run_wmr_circle", "wmr_metrics"]


def wmr_metrics(series: dict[str, np.ndarray], config: WmrConfig, body_radius: float) -> dict:
    """Metrics of a ``wmr-circle`` series (see the README's table for each key)."""
    m = swarm_metrics(
        series,
        temperature_target=config.temperature_target,
        potential_target=config.potential_target,
    )
    if m.get("steps", 0) == 0:
        return m
    t = series["t"]
    half = t >= t[-1] / 2
    steady = t >= config.bounds.switch_time
    robot_center_err = np.linalg.norm(series["robot_center"] - series["center_ref"], axis=1)
    track = series["tracking_error"]  # (K, N): robot vs member at each tick's end
    dist = series["min_robot_distance"]
    m.update(
        center_rmse_steady=float(np.sqrt(np.mean(robot_center_err[half] ** 2))),
        max_abs_u_steady=float(np.max(series["max_abs_u"][steady])) if steady.any() else None,
        allocation_infeasible_steps_steady=int(np.sum(~series["feasible"][steady])),
        robot_tracking_rmse=float(np.sqrt(np.mean(track[half] ** 2))),
        robot_tracking_max=float(np.max(track[half])),
        min_robot_distance=float(np.min(dist)),
        robot_collisions=int(np.sum(dist < 2 * body_radius)),
        collision_distance=2 * body_radius,
        wheel_saturation_steps=int(np.sum(np.any(series["wheel_saturated"], axis=1))),
    )
    return m


def run_wmr_circle(
    config: WmrConfig,
    out: str | Path | None = None,
    *,
    video: str | None = "mp4",
    width: int = 480,
    height: int = 360,
    fps: int = 20,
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
        after each frame time).
    """
    if video not in (None, "mp4", "gif"):
        raise ValueError(f"video must be 'mp4', 'gif' or None, got {video!r}")
    if not (isinstance(fps, int) and 1 <= fps <= config.loop.control_hz):
        raise ValueError(f"fps must be an integer in [1, {config.loop.control_hz}], got {fps!r}")
    rng = np.random.default_rng(config.seed)
    loop = build_two_loop(config)
    out_dir = Path(out) if out is not None else None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    writer = None
    video_path = None
    if video is not None and out_dir is not None:
        from swarm_env.output.render import Camera
        from swarm_env.output.video import VideoWriter

        video_path = out_dir / f"wmr-circle.{video}"
        writer = VideoWriter(video_path, fps)
        camera = Camera.framing((0.0, 0.0), config.radius + 4.5, width=width, height=height)
    rec = Recorder()
    error = None
    wbar = loop.sim.model.params.center_weights
    wbar = wbar / wbar.sum()
    ticks = int(round(config.duration * config.loop.control_hz))
    frame_every = 1.0 / fps
    next_frame = 0.0
    trail: list[np.ndarray] = []
    robot_trail: list[np.ndarray] = []
    trail_frames = int(1.5 * fps)  # each robot's last 1.5 s, in its colour
    circle = np.array([config.reference.center(s)[0] for s in np.linspace(0, 2 * np.pi, 120)])
    wall0 = time.perf_counter()
    try:
        loop.reset(*config.initial_state(rng))
        for _ in tqdm(range(ticks), desc="wmr-circle", disable=not progress, leave=False):
            tick = loop.tick()
            st = tick.robots
            rec.add_step(tick.step, config.reference.center(tick.t)[0])
            pos = st.position
            diff = pos[:, None, :] - pos[None, :, :]
            d = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
            np.fill_diagonal(d, np.inf)
            robot_center = wbar @ pos
            rec.add(
                robot_xy=pos,
                member_xy=tick.member_position,
                tracking_error=tick.tracking_error,
                robot_center=robot_center,
                min_robot_distance=float(d.min()),
                wheel_saturated=tick.wheel_saturated,
            )
            if writer is not None and tick.t + 1e-9 >= next_frame:
                from swarm_env.output.render import render_frame

                next_frame += frame_every
                trail.append(robot_center)
                robot_trail = (robot_trail + [pos])[-trail_frames:]
                tails = np.array(robot_trail)  # (F, N, 2)
                colors = loop.world.robot_colors
                frame = render_frame(
                    loop.world,
                    camera,
                    overlay={
                        "t": f"{tick.t:5.1f} s",
                        "T": f"{tick.step.evaluation.outputs.temperature:6.2f}",
                        "J": f"{tick.step.evaluation.outputs.potential:6.2f}",
                        "max|u|": f"{np.max(np.abs(tick.step.u)):5.1f} N",
                        "grey": "desired center path",
                        "black": "robots' center",
                    },
                    paths=[(circle[:, :2], (150, 150, 150), 3), (np.array(trail), (0, 0, 0))]
                    + [(tails[:, i], colors[i], 3) for i in range(len(colors))],
                    markers=[(robot_center, (0, 0, 0))],
                )
                writer.append(frame)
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
        video=str(video_path) if video_path is not None else None,
        config={
            k: v
            for k, v in asdict(config).items()
            if k not in ("params", "gains", "disturbance", "bounds", "loop")
        },
        disturbance=asdict(config.disturbance),
        bounds=asdict(config.bounds),
        loop=asdict(config.loop),
        params=config.params.to_dict(),
        gains=asdict(config.gains),
    )
    result = RunResult(metrics, series, error=error)
    if out_dir is not None:
        from swarm_env.output.plots import plot_inputs, plot_outputs, plot_paths

        write_json(out_dir / "metrics.json", metrics)
        rec.save(out_dir / "series.npz")
        result.files = {"metrics": str(out_dir / "metrics.json")}
        if len(rec):
            series_tj = dict(series)
            series_tj["temperature_ref"] = np.full(len(rec), config.temperature_target)
            series_tj["potential_ref"] = np.full(len(rec), config.potential_target)
            result.files["outputs_plot"] = str(
                plot_outputs(series_tj, out_dir / "outputs.png", title="wmr-circle: T and J")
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
        if video_path is not None:
            result.files["video"] = str(video_path)
    if error is not None:
        raise RuntimeError(f"wmr-circle run failed after {len(rec)} ticks: {error}")
    return result
