"""Benchmark of the Gymnasium environments, measured in one run on this machine.

* overhead: each env's step against the bare loop it wraps, on the same trajectory
  (residual mode with zero action *is* the scenario's closed loop): ``EnergeticSwarm-v0``
  against ``TwoLoop.tick()`` of ``build_two_loop(WmrConfig())``, and
  ``EnergeticSwarmPointMass-v0`` against ``SwarmSimulation.step()`` with the same
  sliding controller, QP allocation, bounds and disturbance. Both envs are made with
  ``gymnasium.make`` (TimeLimit, OrderEnforcing and the passive checker included).
* scaling: steps/s and real-time factor (simulated s per wall s) of the point-mass env
  at M = 6, 20 and 100 members.
* batched: env steps/s of N point-mass envs through ``gymnasium.make_vec`` with the
  native ``PointMassVectorEnv`` (``vectorization_mode="vector_entry_point"``) against a
  ``SyncVectorEnv`` of N single envs, N = 32 and 256, residual mode with zero action,
  the two timed alternately in one run; the ratio is the speed-up.

:func:`expert_nu_percentiles` is how the action scales were chosen.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from benchmarks.common import format_rows

__all__ = ["bench_envs", "bench_vector", "expert_nu_percentiles"]


def _best_time(run: Callable[[], Callable[[], None]], steps: int, repeats: int) -> float:
    """Best wall time per step over ``repeats`` runs of ``steps`` steps.

    ``run()`` prepares a fresh episode (not timed) and returns the step callable.
    """
    return min(_time_once(run, steps) for _ in range(repeats))


def _time_once(run: Callable[[], Callable[[], None]], steps: int) -> float:
    step = run()
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    return (time.perf_counter() - t0) / steps


def _best_pair(
    run_a: Callable[[], Callable[[], None]],
    run_b: Callable[[], Callable[[], None]],
    steps: int,
    repeats: int,
) -> tuple[float, float]:
    """Best times per step of two loops, their runs interleaved (A B A B ...) so that a
    load change on the machine hits both alike."""
    ta, tb = np.inf, np.inf
    for _ in range(repeats):
        ta = min(ta, _time_once(run_a, steps))
        tb = min(tb, _time_once(run_b, steps))
    return ta, tb


def _robot_overhead(steps: int, repeats: int) -> dict:
    import gymnasium

    from swarm_env import envs  # noqa: F401  (registration)
    from swarm_env.scenarios.wmr_circle import WmrConfig, build_two_loop

    config = WmrConfig()
    warm = 12  # first ticks: OSQP set-up, PyBullet contact start
    env = gymnasium.make("EnergeticSwarm-v0", action_mode="residual")
    zero = np.zeros(env.action_space.shape, dtype=np.float32)

    def run_env() -> Callable[[], None]:
        env.reset(seed=0)
        for _ in range(warm):
            env.step(zero)
        return lambda: env.step(zero)

    loops = []

    def run_bare() -> Callable[[], None]:
        while loops:
            loops.pop().world.close()
        loop = build_two_loop(config)
        loops.append(loop)
        loop.reset(*config.initial_state(np.random.default_rng(0)))
        for _ in range(warm):
            loop.tick()
        return loop.tick

    try:
        t_env, t_bare = _best_pair(run_env, run_bare, steps, repeats)
    finally:
        env.close()
        while loops:
            loops.pop().world.close()
    return _row("EnergeticSwarm-v0 (6 robots)", "TwoLoop.tick", t_env, t_bare)


def _point_mass_overhead(steps: int, repeats: int, num_members: int = 6) -> dict:
    import gymnasium

    from swarm_env import envs  # noqa: F401
    from swarm_env.core.model import SwarmModel
    from swarm_env.core.simulation import SwarmSimulation
    from swarm_env.core.sliding import SlidingController
    from swarm_env.envs.tasks import circle_task

    # collision_distance=0: a close pass must not end the env's episode early (the bare
    # loop has no termination); the distance is still computed every step
    env = gymnasium.make(
        "EnergeticSwarmPointMass-v0",
        action_mode="residual",
        num_members=num_members,
        collision_distance=0.0,
    )
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    task = circle_task(num_members=num_members)
    warm = 12

    def run_env() -> Callable[[], None]:
        env.reset(seed=0)
        for _ in range(warm):
            env.step(zero)
        return lambda: env.step(zero)

    def run_bare() -> Callable[[], None]:
        sim = SwarmSimulation(
            SwarmModel(task.params),
            task.make_reference(task.temperature_target, task.potential_target),
            controller=SlidingController(task.gains),
            disturbance=task.disturbance,
            dt=1.0 / 60.0,
            allocation="qp",
            bounds=task.bounds,
        )
        sim.reset(*task.initial_state(np.random.default_rng(0)))
        for _ in range(warm):
            sim.step()
        return sim.step

    try:
        t_env, t_bare = _best_pair(run_env, run_bare, steps, repeats)
    finally:
        env.close()
    label = f"EnergeticSwarmPointMass-v0 (M={num_members})"
    return _row(label, "SwarmSimulation.step", t_env, t_bare)


def _row(env: str, bare: str, t_env: float, t_bare: float) -> dict:
    return {
        "env": env,
        "bare loop": bare,
        "env_us/step": t_env * 1e6,
        "bare_us/step": t_bare * 1e6,
        "env/bare": t_env / t_bare,
        "env_steps/s": 1.0 / t_env,
        "env_realtime_x": (1.0 / 60.0) / t_env,
    }


def _point_mass_scaling(sizes: tuple[int, ...], steps: int, repeats: int) -> list[dict]:
    import gymnasium

    from swarm_env import envs  # noqa: F401

    rows = []
    for m in sizes:
        # collision_distance=0: a close pass must not end the timed stretch (the check
        # itself still runs every step)
        env = gymnasium.make(
            "EnergeticSwarmPointMass-v0",
            num_members=m,
            action_mode="residual",
            collision_distance=0.0,
        )
        zero = np.zeros(env.action_space.shape, dtype=np.float32)

        def run(env=env, zero=zero) -> Callable[[], None]:
            env.reset(seed=0)
            return lambda: env.step(zero)

        try:
            t = _best_time(run, steps, repeats)
        finally:
            env.close()
        rows.append(
            {
                "members": m,
                "obs_dim": int(env.observation_space.shape[0]),
                "us/step": t * 1e6,
                "steps/s": 1.0 / t,
                "realtime_x": (1.0 / 60.0) / t,
            }
        )
    return rows


def bench_vector(sizes: tuple[int, ...] = (32, 256), steps: int = 200, repeats: int = 3) -> list:
    """Batched point-mass env against SyncVectorEnv: env steps/s and their ratio."""
    import gymnasium

    from swarm_env import envs  # noqa: F401

    rows = []
    for n in sizes:
        made = {
            mode: gymnasium.make_vec(
                "EnergeticSwarmPointMass-v0",
                num_envs=n,
                vectorization_mode=mode,
                action_mode="residual",
            )
            for mode in ("vector_entry_point", "sync")
        }
        zero = np.zeros((n, 4), dtype=np.float32)

        def run(env, zero=zero) -> Callable[[], Callable[[], None]]:
            def start() -> Callable[[], None]:
                env.reset(seed=0)
                for _ in range(5):
                    env.step(zero)
                return lambda: env.step(zero)

            return start

        # SyncVectorEnv steps N single envs: fewer steps keep its share of the run sane
        sync_steps = max(steps * 8 // n, 10)
        t_vec, t_sync = np.inf, np.inf
        try:
            for _ in range(repeats):
                t_vec = min(t_vec, _time_once(run(made["vector_entry_point"]), steps))
                t_sync = min(t_sync, _time_once(run(made["sync"]), sync_steps))
        finally:
            for env in made.values():
                env.close()
        rows.append(
            {
                "num_envs": n,
                "batched_env_steps/s": n / t_vec,
                "sync_env_steps/s": n / t_sync,
                "batched/sync": t_sync / t_vec,
                "batched_ms/step": t_vec * 1e3,
            }
        )
    return rows


def expert_nu_percentiles(
    env_id: str = "EnergeticSwarm-v0",
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4),
    steps: int = 1800,
    q: float = 99.5,
    **kwargs: object,
) -> np.ndarray:
    """Per-channel ``q``-th percentile of the expert's |nu| over full episodes.

    Runs ``env_id`` in residual mode with zero action (the scenario's own closed loop)
    and collects ``info["nu"]``, the sliding controller's unclipped virtual input.

    Returns
    -------
    (n + 2,) array
        m/s^2 (center channels), 1/s (T rate), J units / s^2 (J second derivative).
    """
    import gymnasium

    from swarm_env import envs  # noqa: F401

    env = gymnasium.make(env_id, action_mode="residual", **kwargs)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    nus = []
    try:
        for seed in seeds:
            env.reset(seed=seed)
            for _ in range(steps):
                _, _, terminated, truncated, info = env.step(zero)
                nus.append(info["nu"])
                if terminated or truncated:
                    break
    finally:
        env.close()
    return np.percentile(np.abs(np.array(nus)), q, axis=0)


def bench_envs(quick: bool = False) -> str:
    """Run the environment benchmarks and return the tables as text."""
    steps, repeats = (120, 2) if quick else (600, 5)
    overhead = [
        _robot_overhead(steps, repeats),
        _point_mass_overhead(steps, repeats),
        _point_mass_overhead(steps // 2, repeats, num_members=100),
    ]
    scaling = _point_mass_scaling((6, 20, 100), steps // 2 if quick else steps, repeats)
    vector = bench_vector(steps=60 if quick else 200, repeats=2 if quick else 3)
    return "\n\n".join(
        [
            format_rows(
                vector,
                "N point-mass envs: batched PointMassVectorEnv vs SyncVectorEnv (env steps/s)",
            ),
            format_rows(
                overhead,
                "env step vs the bare loop it wraps (same trajectory; target env/bare <= 1.2)",
            ),
            format_rows(scaling, "EnergeticSwarmPointMass-v0 (circle task) by member count"),
        ]
    )
