"""Training callbacks (import stable-baselines3): learning curves, best model, swarm logs.

:class:`CurveCallback` evaluates the deterministic policy every ``eval_freq`` steps (and
before the first step) on ``n_episodes`` full episodes of the batched point-mass env,
seeds ``seed + i``, and records the paired-comparison metrics
(:mod:`swarm_env.rl.statistics`) against steps in ``eval/curve.csv`` (one row per
evaluation: means over the episodes) and ``eval/evaluations.npz`` (SB3's EvalCallback
format: per-episode returns and lengths). It keeps the best model (and its
VecNormalize statistics) by ``select``: ``"return"`` (highest mean return) or
``"targets"`` (highest mean return among the evaluations with no termination whose
mean center RMSE, T and J errors are within ``limits`` times the expert's on the same
episodes; the best return if none qualifies).
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from swarm_env.envs.expert import ExpertPolicy
from swarm_env.envs.vector import PointMassVectorEnv
from swarm_env.rl.records import EpisodeRecord
from swarm_env.rl.statistics import episode_metrics

__all__ = ["CurveCallback", "batched_episodes", "info_logger", "save_stats_callback"]

CURVE_KEYS = ("return", "center_rmse", "temperature_error", "potential_error", "effort")


def batched_episodes(
    act: Callable[[np.ndarray], np.ndarray],
    env_kwargs: Mapping[str, Any],
    n_episodes: int,
    seed: int,
    max_steps: int | None = None,
) -> list[dict[str, Any]]:
    """Metrics of ``n_episodes`` episodes run together on the batched point-mass env.

    Episode ``i`` starts from ``reset(seed=seed + i)`` and ends at its first termination
    or truncation; ``act`` maps a batch of observations to actions.
    """
    kwargs = dict(env_kwargs)
    if max_steps is not None:
        kwargs["max_episode_steps"] = int(max_steps)
    env = PointMassVectorEnv(n_episodes, **kwargs)
    obs, info = env.reset(seed=seed)
    cols: dict[str, list[np.ndarray]] = {
        k: [] for k in ("t", "center_error", "temperature", "potential", "reward", "u_effort",
                        "saturated", "infeasible", "collision")
    }  # fmt: skip
    alive = np.ones(n_episodes, dtype=bool)
    length = np.zeros(n_episodes, dtype=int)
    terminated = np.zeros(n_episodes, dtype=bool)
    reason = np.full(n_episodes, None, dtype=object)
    while alive.any():
        for key in ("t", "center_error", "temperature", "potential"):
            cols[key].append(info[key].copy())
        obs, reward, term, trunc, info = env.step(act(obs))
        cols["reward"].append(reward)
        for key in ("u_effort", "saturated", "infeasible", "collision"):
            cols[key].append(info[key].copy())
        length[alive] += 1
        ended = alive & (term | trunc)
        terminated |= ended & term
        reason[ended & term] = info["termination"][ended & term]
        alive &= ~ended
    env.close()
    arrays = {k: np.stack(v) for k, v in cols.items()}
    task = env.task
    out = []
    for i in range(n_episodes):
        k = length[i]
        series = {key: arr[:k, i] for key, arr in arrays.items()}
        rec = EpisodeRecord(
            policy="", env_id="", action_mode=env.action_mode, episode=i, seed=seed + i,
            obs0=np.zeros(0), disturbance=np.zeros((k, 0)), max_abs_u=np.zeros(k),
            terminated=bool(terminated[i]), truncated=not terminated[i], termination=reason[i],
            **series,
        )  # fmt: skip
        out.append(
            episode_metrics(
                rec,
                temperature_target=task.temperature_target,
                potential_target=task.potential_target,
                dt=env.dt,
                max_steps=env.max_episode_steps,
            )
        )
    return out


class CurveCallback(BaseCallback):
    """Learning curve and best model on the batched point-mass env (see the module doc).

    Parameters
    ----------
    env_kwargs : mapping
        Point-mass env keywords, ``action_mode`` included (the training env's).
    out_dir : path
        Run folder: ``eval/`` and ``best_model.zip`` go there.
    eval_freq : int
        Environment steps between evaluations.
    n_episodes, seed, max_steps : int
        Evaluation episodes (seeds ``seed + i``) and their length.
    select : {"return", "targets"}
    limits : mapping, optional
        ``select="targets"``: largest ratios to the expert of ``center_rmse``,
        ``temperature_error``, ``potential_error`` (and ``effort``).
    """

    def __init__(
        self,
        env_kwargs: Mapping[str, Any],
        out_dir: str | Path,
        *,
        eval_freq: int,
        n_episodes: int,
        seed: int,
        max_steps: int | None = None,
        select: str = "return",
        limits: Mapping[str, float] | None = None,
    ) -> None:
        super().__init__()
        self.env_kwargs = dict(env_kwargs)
        self.out_dir = Path(out_dir)
        self.eval_freq = int(eval_freq)
        self.n_episodes = int(n_episodes)
        self.seed = int(seed)
        self.max_steps = max_steps
        self.select = select
        self.limits = dict(limits or {})
        self.rows: list[dict[str, float]] = []
        self.returns: list[list[float]] = []
        self.lengths: list[list[int]] = []
        self.best_index: int | None = None
        self._last = -self.eval_freq
        self._expert: dict[str, float] | None = None

    def _act(self, obs: np.ndarray) -> np.ndarray:
        vn = self.model.get_vec_normalize_env()
        if vn is not None:
            obs = vn.normalize_obs(obs)
        action, _ = self.model.predict(obs, deterministic=True)
        return action

    def _means(self, metrics: list[dict[str, Any]]) -> dict[str, float]:
        out = {k: float(np.mean([m[k] for m in metrics])) for k in CURVE_KEYS}
        out["terminations"] = float(sum(m["terminated"] for m in metrics))
        out["success"] = float(np.mean([m["success"] for m in metrics]))
        return out

    def _on_training_start(self) -> None:
        if self.select == "targets" and self._expert is None:
            kwargs = dict(self.env_kwargs, action_mode="residual")
            expert = ExpertPolicy(PointMassVectorEnv(1, **kwargs))
            runs = batched_episodes(
                lambda o: expert.predict(o)[0], kwargs, self.n_episodes, self.seed, self.max_steps
            )
            self._expert = self._means(runs)
        if not self.rows:
            self.evaluate()

    def _on_step(self) -> bool:
        if self.num_timesteps - self._last >= self.eval_freq:
            self.evaluate()
        return True

    def _qualifies(self, row: Mapping[str, float]) -> bool:
        if self._expert is None or row["terminations"] > 0:
            return False
        return all(row[k] <= lim * self._expert[k] for k, lim in self.limits.items())

    def evaluate(self) -> dict[str, float]:
        """Evaluate now, log, append to the curve and keep the model if it is the best."""
        self._last = self.num_timesteps
        metrics = batched_episodes(
            self._act, self.env_kwargs, self.n_episodes, self.seed, self.max_steps
        )
        row = {"timesteps": float(self.num_timesteps), **self._means(metrics)}
        if self._expert is not None:
            row["qualifies"] = float(self._qualifies(row))
        self.rows.append(row)
        self.returns.append([m["return"] for m in metrics])
        self.lengths.append([m["steps"] for m in metrics])
        for key in (*CURVE_KEYS, "terminations"):
            self.logger.record(f"eval/{key}", row[key])
        if self._is_best(len(self.rows) - 1):
            self.best_index = len(self.rows) - 1
            self.model.save(str(self.out_dir / "best_model.zip"))
            vn = self.model.get_vec_normalize_env()
            if vn is not None:
                vn.save(str(self.out_dir / "best_vecnormalize.pkl"))
        self._write()
        return row

    def _is_best(self, i: int) -> bool:
        if self.best_index is None:
            return True
        new, old = self.rows[i], self.rows[self.best_index]
        if self.select == "targets":
            if bool(new.get("qualifies")) != bool(old.get("qualifies")):
                return bool(new.get("qualifies"))
        return new["return"] > old["return"]

    def _write(self) -> None:
        folder = self.out_dir / "eval"
        folder.mkdir(parents=True, exist_ok=True)
        keys = list(self.rows[0])
        with (folder / "curve.csv").open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=keys)
            writer.writeheader()
            writer.writerows(self.rows)
        np.savez(
            folder / "evaluations.npz",
            timesteps=np.array([int(r["timesteps"]) for r in self.rows]),
            results=np.array(self.returns),
            ep_lengths=np.array(self.lengths),
        )

    @property
    def expert_means(self) -> dict[str, float] | None:
        """The expert's means on the evaluation episodes (``select="targets"``)."""
        return self._expert


def save_stats_callback(path: Path) -> BaseCallback:
    """Callback saving the VecNormalize statistics next to SB3's new best model."""

    class SaveVecNormalize(BaseCallback):
        def _on_step(self) -> bool:
            vn = self.model.get_vec_normalize_env()
            if vn is not None:
                vn.save(str(path))
            return True

    return SaveVecNormalize()


def info_logger(every: int) -> BaseCallback:
    """Swarm errors to TensorBoard (``swarm/``) and a training history for train.json."""

    class SwarmInfoLogger(BaseCallback):
        """Every ``every`` steps (at the end of a rollout): the mean center error, |T - 1|,
        saturated and infeasible share of the steps since the last record, and the mean
        length and return of SB3's last 100 training episodes."""

        def _on_training_start(self) -> None:
            if hasattr(self, "history"):  # a second learn() call continues the record
                return
            self._sums = np.zeros(4)
            self._count = 0
            self._last = -every
            self.history: dict[str, list[float]] = {
                k: [] for k in ("timesteps", "ep_len_mean", "ep_rew_mean", "center_error")
            }

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", ()):
                if "center_error" in info:
                    self._sums += (
                        info["center_error"],
                        abs(info["temperature"] - 1.0),
                        float(info.get("saturated", False)),
                        float(info.get("infeasible", False)),
                    )
                    self._count += 1
            return True

        def _on_rollout_end(self) -> None:
            if not self._count or self.num_timesteps - self._last < every:
                return
            mean = self._sums / self._count
            names = ("center_error", "temperature_error_abs", "saturated", "infeasible")
            for name, val in zip(names, mean, strict=True):
                self.logger.record(f"swarm/{name}", float(val))
            episodes = list(self.model.ep_info_buffer or [])
            if episodes:
                h = self.history
                h["timesteps"].append(int(self.num_timesteps))
                h["ep_len_mean"].append(float(np.mean([e["l"] for e in episodes])))
                h["ep_rew_mean"].append(float(np.mean([e["r"] for e in episodes])))
                h["center_error"].append(float(mean[0]))
            self._sums[:] = 0.0
            self._count = 0
            self._last = self.num_timesteps

    return SwarmInfoLogger()
