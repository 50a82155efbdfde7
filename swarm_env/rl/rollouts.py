"""Episodes of one policy on one env, recorded step by step (for :func:`compare`).

Episode ``k`` of every policy starts from ``env.reset(seed=seed + k)``; each policy gets
its own env instance per action mode (:class:`Runner`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from swarm_env.rl.envs import make_env
from swarm_env.rl.policies import PolicySpec
from swarm_env.rl.records import EpisodeRecord
from swarm_env.rl.statistics import SuccessCriteria, episode_metrics

__all__ = ["EpisodeRecord", "Runner", "run_episode"]


def run_episode(
    env: Any, agent: Any, seed: int, *, label: str = "", episode: int = 0
) -> EpisodeRecord:
    """Run one episode of ``agent`` on ``env`` from ``reset(seed=seed)``, recording every step.

    The episode ends on termination or truncation (the env's TimeLimit).
    """
    obs, info = env.reset(seed=int(seed))
    base = env.unwrapped
    agent.start(env, int(seed))
    dist_fn = base.task.disturbance
    m, n = base.num_members, base.dim
    cols: dict[str, list[Any]] = {
        k: []
        for k in (
            "t",
            "disturbance",
            "center_error",
            "temperature",
            "potential",
            "reward",
            "u_effort",
            "max_abs_u",
            "saturated",
            "infeasible",
            "collision",
        )
    }
    obs0 = np.array(obs, copy=True)
    state = info
    terminated = truncated = False
    while not (terminated or truncated):
        t = float(state["t"])
        cols["t"].append(t)
        cols["disturbance"].append(dist_fn(t, m) if dist_fn is not None else np.zeros((m, n)))
        cols["center_error"].append(state["center_error"])
        cols["temperature"].append(state["temperature"])
        cols["potential"].append(state["potential"])
        action = agent.act(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        cols["reward"].append(reward)
        cols["u_effort"].append(info["u_effort"])
        cols["max_abs_u"].append(info["max_abs_u"])
        cols["saturated"].append(info["saturated"])
        cols["infeasible"].append(info["infeasible"])
        cols["collision"].append(info["collision"])
        state = info
    arrays = {k: np.array(v) for k, v in cols.items()}
    for k in ("saturated", "infeasible", "collision"):
        arrays[k] = arrays[k].astype(bool)
    return EpisodeRecord(
        policy=label,
        env_id=env.spec.id if env.spec is not None else "",
        action_mode=str(base.action_mode),
        episode=int(episode),
        seed=int(seed),
        obs0=obs0,
        terminated=bool(terminated),
        truncated=bool(truncated),
        termination=info.get("termination"),
        **arrays,
    )


class Runner:
    """Runs policies on one env id, one env instance per action mode."""

    def __init__(
        self,
        env_id: str,
        env_kwargs: Mapping[str, Any],
        steps: int | None,
        criteria: SuccessCriteria,
    ) -> None:
        self.env_id = env_id
        self.env_kwargs = dict(env_kwargs)
        self.steps = steps
        self.criteria = criteria
        self._envs: dict[str, Any] = {}

    def env(self, mode: str) -> Any:
        if mode not in self._envs:
            self._envs[mode] = make_env(
                self.env_id, mode, env_kwargs=self.env_kwargs, max_episode_steps=self.steps
            )
        return self._envs[mode]

    def run(self, spec: PolicySpec, agent: Any, seeds: Sequence[int], bar: Any) -> list:
        env = self.env(spec.action_mode)
        base = env.unwrapped
        max_steps = env.spec.max_episode_steps if env.spec is not None else None
        out = []
        for k, seed in enumerate(seeds):
            rec = run_episode(env, agent, seed, label=spec.label, episode=k)
            rec.metrics = episode_metrics(
                rec,
                temperature_target=base.task.temperature_target,
                potential_target=base.task.potential_target,
                dt=base.dt,
                max_steps=max_steps or len(rec.t),
                success=self.criteria,
            )
            out.append(rec)
            bar.update(1)
        return out

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs.clear()
