"""Benchmark of the robot layer, measured in one run on this machine.

* loop: the whole two-loop scheme (swarm model + sliding laws + QP allocation +
  DFL tracker + PyBullet) against bare ``stepSimulation`` of the same six robots
  for the same number of physics steps;
* render: :func:`render_frame` (TinyRenderer + overlay, paths, markers) against a
  bare ``getCameraImage`` of the same world at the same resolution.
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks.common import format_rows

__all__ = ["bench_robots"]


def _loop_vs_bare(ticks: int) -> dict:
    from swarm_env.robots.world import RobotWorld
    from swarm_env.scenarios.wmr_circle import WmrConfig, build_two_loop

    config = WmrConfig()
    loop = build_two_loop(config)
    try:
        loop.reset(*config.initial_state(np.random.default_rng(0)))
        for _ in range(12):  # warm-up: first window, OSQP set-up
            loop.tick()
        t0 = time.perf_counter()
        for _ in range(ticks):
            loop.tick()
        t_loop = time.perf_counter() - t0
    finally:
        loop.world.close()
    steps = ticks * config.loop.substeps
    with RobotWorld(config.num_members, physics_hz=config.loop.physics_hz) as world:
        x0, v0 = config.initial_state(np.random.default_rng(0))
        world.reset(x0, np.arctan2(v0[:, 1], v0[:, 0]), speeds=np.linalg.norm(v0, axis=1))
        speed = np.full(config.num_members, 40.0)
        world.set_wheel_speeds(speed, speed * 0.9)  # driving, turning gently
        world.step(24)
        t0 = time.perf_counter()
        world.step(steps)
        t_bare = time.perf_counter() - t0
    sim_time = ticks / config.loop.control_hz
    return {
        "physics_steps": steps,
        "loop_s": t_loop,
        "bare_physics_s": t_bare,
        "loop/bare": t_loop / t_bare,
        "loop_realtime_x": sim_time / t_loop,
        "bare_realtime_x": sim_time / t_bare,
    }


def _render_vs_bare(frames: int, width: int, height: int) -> dict:
    from swarm_env.output.render import Camera, render_frame
    from swarm_env.robots.world import RobotWorld

    with RobotWorld(6) as world:
        rng = np.random.default_rng(1)
        world.reset(rng.uniform(-6, 6, (6, 2)), rng.uniform(-3, 3, 6))
        cam = Camera.framing((0.0, 0.0), 9.5, width=width, height=height)
        view, proj = cam.view_matrix(), cam.projection_matrix()
        circle = np.column_stack([5 * np.cos(np.linspace(0, 6.3, 120)),
                                  5 * np.sin(np.linspace(0, 6.3, 120))])
        overlay = {"t": "1.0 s", "T": "1.00", "J": "30.0", "max|u|": "9.0 N"}
        paths = [(circle, (150, 150, 150), 3), (circle[:40] * 0.9, (0, 0, 0))]
        world.camera_image(view, proj, width, height)
        t0 = time.perf_counter()
        for _ in range(frames):
            world.camera_image(view, proj, width, height)
        t_bare = (time.perf_counter() - t0) / frames
        t0 = time.perf_counter()
        for _ in range(frames):
            render_frame(world, cam, overlay=overlay, paths=paths, markers=[((0, 0), "black")])
        t_ours = (time.perf_counter() - t0) / frames
    return {
        "resolution": f"{width}x{height}",
        "bare_ms": t_bare * 1e3,
        "render_frame_ms": t_ours * 1e3,
        "render/bare": t_ours / t_bare,
    }


def bench_robots(*, quick: bool = False) -> str:
    """Run the robot benchmarks and return the report."""
    loop = _loop_vs_bare(120 if quick else 600)
    render = [_render_vs_bare(5 if quick else 20, w, h) for w, h in ((480, 360), (640, 480))]
    return "\n\n".join(
        [
            format_rows([loop], "two-loop scheme (6 robots, 240 Hz physics, 60 Hz control) vs "
                        "bare stepSimulation, same physics steps"),
            format_rows(render, "render_frame vs bare getCameraImage (TinyRenderer)"),
        ]
    )
