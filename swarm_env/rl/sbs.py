"""Side-by-side video: the expert and an agent from the same initial state (``sbs-video``).

Two env instances with ``render_mode="rgb_array"`` are reset with the same seed; each
step both act, and every ``60 / fps``-th step their frames are put next to each other
(expert left, agent right) under a label bar (PIL) naming the policy and showing its
running center error. An episode that ends first keeps its last frame, marked with the
cause, while the other runs on. Headless: TinyRenderer (robots) or PIL (point masses).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from swarm_env.envs.spec import CONTROL_HZ
from swarm_env.errors import InvalidValueError
from swarm_env.rl.envs import make_env
from swarm_env.rl.policies import PolicySpec, make_agent, parse_policies

__all__ = ["SbsResult", "label_frame", "side_by_side", "side_by_side_video"]

_BAR_PX = 22


def _font() -> Any:
    try:
        return ImageFont.load_default(size=13)
    except TypeError:  # Pillow < 10.1 has no sized default font
        return ImageFont.load_default()


def label_frame(frame: np.ndarray, title: str, detail: str = "") -> np.ndarray:
    """``frame`` with a dark bar on top holding ``title`` (and ``detail`` on the right)."""
    h, w = frame.shape[:2]
    canvas = Image.new("RGB", (w, h + _BAR_PX), (30, 30, 30))
    canvas.paste(Image.fromarray(np.ascontiguousarray(frame[:, :, :3])), (0, _BAR_PX))
    draw = ImageDraw.Draw(canvas)
    font = _font()
    draw.text((6, 4), title, fill=(255, 255, 255), font=font)
    if detail:
        right = draw.textbbox((0, 0), detail, font=font)[2]
        draw.text((max(w - right - 6, w // 2), 4), detail, fill=(220, 220, 120), font=font)
    return np.asarray(canvas, dtype=np.uint8)


def side_by_side(left: np.ndarray, right: np.ndarray, gap: int = 4) -> np.ndarray:
    """Two frames of the same height next to each other, with a white gap."""
    if left.shape[0] != right.shape[0]:
        raise InvalidValueError(
            f"frames must have the same height, got {left.shape} and {right.shape}"
        )
    sep = np.full((left.shape[0], gap, 3), 255, dtype=np.uint8)
    return np.concatenate([left[:, :, :3], sep, right[:, :, :3]], axis=1)


@dataclass
class SbsResult:
    """What :func:`side_by_side_video` wrote.

    Attributes
    ----------
    path : pathlib.Path
    frames : int
    steps : dict
        policy label -> steps run.
    termination : dict
        policy label -> termination cause or None.
    first_observations_equal : bool
        Both envs started from the same observation.
    """

    path: Path
    frames: int
    steps: dict[str, int]
    termination: dict[str, str | None]
    first_observations_equal: bool


def side_by_side_video(
    env_id: str,
    policy: str,
    out: str | Path,
    *,
    seed: int = 0,
    steps: int | None = None,
    fps: int = 20,
    expert: str = "expert",
    width: int | None = None,
    height: int | None = None,
) -> SbsResult:
    """Write a two-panel video: ``expert`` (left) and ``policy`` (right), same initial state.

    Parameters
    ----------
    env_id : str
    policy : str
        A model ``PATH.zip`` (or any policy name of :mod:`swarm_env.rl.policies`).
    out : path
        ``.mp4`` or ``.gif`` (its folder is created).
    seed : int
        Reset seed of both envs.
    steps : int, optional
        Episode length (default the registered 1800 steps).
    fps : int
        Frames per simulated second, dividing 60 (1, 2, 3, 4, 5, 6, 10, 12, 15, 20, 30, 60).
    expert : str
        The left policy (default the expert).
    width, height : int, optional
        Panel size in pixels (env defaults).

    Raises
    ------
    ValueError, FileNotFoundError
        Bad fps, steps, policy name or model path, unsupported suffix.
    """
    from swarm_env.output.video import ALLOWED_SUFFIXES, VideoWriter

    path = Path(out)
    if path.suffix.lower() not in ALLOWED_SUFFIXES:
        raise InvalidValueError(
            f"video file must end with one of {list(ALLOWED_SUFFIXES)}, got {path}"
        )
    if isinstance(fps, bool) or not isinstance(fps, int) or fps < 1 or CONTROL_HZ % fps:
        allowed = [d for d in range(1, CONTROL_HZ + 1) if CONTROL_HZ % d == 0]
        raise InvalidValueError(f"fps must divide {CONTROL_HZ}, one of {allowed}, got {fps!r}")
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
        raise InvalidValueError(f"steps must be an integer >= 1, got {steps!r}")
    specs: list[PolicySpec] = parse_policies([expert, policy])
    size = {k: v for k, v in (("width", width), ("height", height)) if v is not None}
    envs = [
        make_env(
            env_id, s.action_mode, env_kwargs=size, max_episode_steps=steps, render_mode="rgb_array"
        )
        for s in specs
    ]
    agents = [make_agent(s) for s in specs]
    path.parent.mkdir(parents=True, exist_ok=True)
    every = CONTROL_HZ // fps
    try:
        obs = []
        for env, agent in zip(envs, agents, strict=True):
            o, _ = env.reset(seed=seed)
            agent.start(env, seed)
            obs.append(o)
        same_start = bool(np.array_equal(obs[0], obs[1]))
        done = [False, False]
        count = [0, 0]
        errors = [0.0, 0.0]
        cause: list[str | None] = [None, None]
        last: list[np.ndarray | None] = [None, None]
        frames = 0

        def compose() -> np.ndarray:
            panels = []
            for i, (env, spec) in enumerate(zip(envs, specs, strict=True)):
                if not done[i] or last[i] is None:
                    last[i] = env.render()
                status = f"stopped: {cause[i]}" if cause[i] else f"|e| {errors[i]:.2f} m"
                panels.append(
                    label_frame(
                        last[i],
                        f"{spec.label} ({spec.action_mode})",
                        f"t {count[i] / CONTROL_HZ:4.1f} s  {status}",
                    )
                )
            return side_by_side(*panels)

        with VideoWriter(path, fps) as writer:
            k = 0
            while not all(done):
                if k % every == 0:
                    writer.append(compose())
                    frames += 1
                for i, (env, agent) in enumerate(zip(envs, agents, strict=True)):
                    if done[i]:
                        continue
                    o, _, term, trunc, info = env.step(agent.act(obs[i]))
                    obs[i] = o
                    count[i] += 1
                    errors[i] = float(info["center_error"])
                    if term or trunc:
                        done[i] = True
                        cause[i] = info.get("termination") if term else None
                        last[i] = env.render()
                k += 1
            writer.append(compose())  # the final state of both
            frames += 1
    finally:
        for env in envs:
            env.close()
    labels = [s.label for s in specs]
    return SbsResult(
        path,
        frames,
        dict(zip(labels, count, strict=True)),
        dict(zip(labels, cause, strict=True)),
        same_start,
    )
