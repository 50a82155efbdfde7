"""Benchmark of the robot layer, measured in one run on this machine.

* loop: the whole two-loop scheme (swarm model + sliding laws + safe QP allocation +
  DFL tracker + PyBullet) against bare ``stepSimulation`` of the same robots for the
  same number of physics steps: six robots from the start, for tracker rates of 240
  (the default: one tracker step per physics step), 120 and 60 Hz, and 6 and 100 robots
  in the steady state (from tick 300, after the 5 s transient); the bare runs are timed
  interleaved with the loop runs so that both see the same machine load;
* render: :func:`render_frame` (TinyRenderer + overlay, trails, markers) against a bare
  ``getCameraImage`` of the same world, size and camera, for both camera presets at
  480 x 360 and 1280 x 720.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from benchmarks.common import format_rows

__all__ = ["bench_robots"]


def _bare_world(config, x0, v0):
    from swarm_env.robots.world import RobotWorld

    world = RobotWorld(config.num_members, physics_hz=config.loop.physics_hz)
    world.reset(x0, np.arctan2(v0[:, 1], v0[:, 0]), speeds=np.linalg.norm(v0, axis=1))
    speed = np.full(config.num_members, 40.0)
    world.set_wheel_speeds(speed, speed * 0.9)  # driving, turning gently
    world.step(24)
    return world


def _loop_vs_bare(
    ticks: int, tracker_hz: int, rounds: int = 3, *, members: int = 6, warmup: int = 12
) -> dict:
    from swarm_env.robots.two_loop import TwoLoopConfig
    from swarm_env.scenarios.wmr_circle import WmrConfig, build_two_loop

    loop_config = dataclasses.replace(TwoLoopConfig(), tracker_hz=tracker_hz)
    config = WmrConfig(loop=loop_config, num_members=members)
    x0, v0 = config.initial_state(np.random.default_rng(0))
    loop = build_two_loop(config)
    bare = _bare_world(config, x0, v0)
    steps = ticks * config.loop.substeps
    t_loop = t_bare = 0.0
    try:
        loop.reset(x0, v0)
        for _ in range(warmup):  # warm-up: first window, OSQP set-up (or the transient)
            loop.tick()
        for _ in range(rounds):  # interleaved: both see the same load
            t0 = time.perf_counter()
            for _ in range(ticks):
                loop.tick()
            t_loop += time.perf_counter() - t0
            t0 = time.perf_counter()
            bare.step(steps)
            t_bare += time.perf_counter() - t0
    finally:
        loop.world.close()
        bare.close()
    sim_time = rounds * ticks / config.loop.control_hz
    return {
        "members": members,
        "from_tick": warmup,
        "tracker_hz": tracker_hz,
        "physics_steps": rounds * steps,
        "loop_s": t_loop,
        "bare_physics_s": t_bare,
        "loop/bare": t_loop / t_bare,
        "loop_realtime_x": sim_time / t_loop,
        "bare_realtime_x": sim_time / t_bare,
    }


def _render_vs_bare(frames: int, width: int, height: int, preset: str) -> dict:
    from swarm_env.output.render import camera_preset, render_frame
    from swarm_env.robots.world import RobotWorld

    with RobotWorld(6) as world:
        rng = np.random.default_rng(1)
        center = np.array([5.0, 0.0])
        world.reset(center + rng.uniform(-3, 3, (6, 2)), rng.uniform(-3, 3, 6))
        cam = camera_preset(preset, center=center, view_radius=9.5, width=width, height=height)
        view, proj = cam.view_matrix(), cam.projection_matrix()
        angles = np.linspace(0, 2 * np.pi, 121)
        circle = np.column_stack([5 * np.cos(angles), 5 * np.sin(angles)])
        overlay = {
            "t": " 12.3 s",
            "T": " 1.02 (target 1)",
            "J": " 30.4 (target 30)",
            "max|u|": " 9.0 N",
            "closest": "1.21 m",
        }
        tails = [(circle[i : i + 40] * 0.9 + 0.1 * k, (31, 119, 180), 3) for k, i in
                 enumerate(range(0, 60, 10))]  # fmt: skip
        paths = [(circle, (150, 150, 150), 3), (circle[:40] * 0.95, (0, 0, 0)), *tails]
        markers = [(center, (255, 255, 255)), (center + 0.1, (0, 0, 0))]
        world.camera_image(view, proj, width, height)
        t_bare = t_ours = 0.0
        for _ in range(frames):  # interleaved, like the loop benchmark
            t0 = time.perf_counter()
            world.camera_image(view, proj, width, height)
            t_bare += time.perf_counter() - t0
            t0 = time.perf_counter()
            render_frame(world, cam, overlay=overlay, paths=paths, markers=markers)
            t_ours += time.perf_counter() - t0
    return {
        "camera": preset,
        "resolution": f"{width}x{height}",
        "bare_ms": t_bare / frames * 1e3,
        "render_frame_ms": t_ours / frames * 1e3,
        "render/bare": t_ours / t_bare,
    }


def bench_robots(*, quick: bool = False) -> str:
    """Run the robot benchmarks and return the report."""
    ticks = 120 if quick else 400
    loops = [_loop_vs_bare(ticks, hz) for hz in (240, 120, 60)]
    # the steady state (after the 5 s transient), at 6 and 100 robots
    steady = 60 if quick else 120
    loops += [_loop_vs_bare(steady, 240, members=m, warmup=300) for m in (6, 100)]
    n = 4 if quick else 15
    render = [
        _render_vs_bare(n, w, h, preset)
        for preset in ("follow", "overview")
        for w, h in ((480, 360), (1280, 720))
    ]
    return "\n\n".join(
        [
            format_rows(
                loops,
                "two-loop scheme (M robots, 240 Hz physics, 60 Hz swarm model, DFL tracker at "
                "tracker_hz, safe allocation) from tick from_tick vs bare stepSimulation, "
                "same physics steps",
            ),
            format_rows(render, "render_frame vs bare getCameraImage (TinyRenderer), same camera"),
        ]
    )
