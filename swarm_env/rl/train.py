"""Training a PPO or SAC agent on a swarm env with stable-baselines3.

:func:`train` writes, in its output folder:

=========================  ==========================================================
``model.zip``              the final model (SB3 format; carries ``swarm_env_meta``)
``vecnormalize.pkl``       its VecNormalize statistics (when normalising)
``best_model.zip``         the model with the best mean evaluation return
``best_vecnormalize.pkl``  the statistics saved with it
``checkpoints/``           ``model_<N>_steps.zip`` + ``model_vecnormalize_<N>_steps.pkl``
``eval/evaluations.npz``   every evaluation (SB3's EvalCallback log)
``tb/``                    TensorBoard logs (``tensorboard --logdir OUT/tb``)
``train.json``             config used, seed, env signature, wall time, evaluations
=========================  ==========================================================

stable-baselines3 and torch are imported inside :func:`train` only, so the package
works without the ``rl`` extra.
"""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.errors import ConfigError
from swarm_env.rl.config import ACTIVATIONS, TrainConfig, algo_class, load_config
from swarm_env.rl.envs import env_signature, make_env
from swarm_env.validation import integer, positive_int

__all__ = ["META_KEY", "TrainResult", "build_config", "train"]

#: Attribute of the saved SB3 model holding what evaluation needs to know (JSON-able).
META_KEY = "swarm_env_meta"
META_FORMAT = 1


@dataclass
class TrainResult:
    """What :func:`train` produced.

    Attributes
    ----------
    out_dir : pathlib.Path
    model_path, best_model_path : pathlib.Path
        ``best_model_path`` is None if no evaluation ran.
    summary : dict
        The content of ``train.json``.
    """

    out_dir: Path
    model_path: Path
    best_model_path: Path | None
    summary: dict[str, Any]


class _EnvFactory:
    """Picklable env constructor for the vectorised envs (SubprocVecEnv pickles it)."""

    def __init__(
        self,
        env_id: str,
        action_mode: str,
        env_kwargs: dict,
        max_steps: int | None,
        training_wrapper: dict | None = None,
    ) -> None:
        self.env_id = env_id
        self.action_mode = action_mode
        self.env_kwargs = env_kwargs
        self.max_steps = max_steps
        self.training_wrapper = training_wrapper

    def __call__(self) -> Any:
        return make_env(
            self.env_id,
            self.action_mode,
            env_kwargs=self.env_kwargs,
            max_episode_steps=self.max_steps,
            training_wrapper=self.training_wrapper,
        )


def _linear(initial: float) -> Any:
    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    return schedule


def _resolve_hyperparams(hyper: Mapping[str, Any]) -> dict[str, Any]:
    """Config values to constructor arguments: ``lin_X`` schedules, activation classes."""
    import torch.nn as nn

    out: dict[str, Any] = {}
    for key, val in hyper.items():
        if isinstance(val, str) and val.startswith("lin_"):
            out[key] = _linear(float(val[4:]))
        elif key == "policy_kwargs":
            kwargs = dict(val)
            if "activation_fn" in kwargs:
                kwargs["activation_fn"] = getattr(nn, ACTIVATIONS[kwargs["activation_fn"]])
            out[key] = kwargs
        else:
            out[key] = val
    return out


def build_config(
    algo: str,
    env_id: str,
    action_mode: str = "virtual",
    *,
    config: str | Path | None = None,
    n_envs: int | None = None,
    hyperparams: Mapping[str, Any] | None = None,
) -> TrainConfig:
    """The checked configuration of a run (see :func:`train` for the parameters)."""
    overrides = dict(hyperparams or {})
    if n_envs is not None:
        overrides["n_envs"] = n_envs
    return load_config(algo, env_id, action_mode, path=config, overrides=overrides)


def _pretrain(model: Any, cfg: TrainConfig, seed: int, callback: Any) -> dict[str, Any]:
    """Behaviour cloning of the expert, then the critic's warm-up (see rl.imitation)."""
    from swarm_env.rl.imitation import CloneConfig, clone_expert, warm_up_critic

    settings = dict(cfg.run["pretrain"])
    clone = CloneConfig(**settings)
    t0 = time.perf_counter()
    history = clone_expert(
        model,
        {"action_mode": cfg.action_mode, **cfg.run["env_kwargs"]},
        clone,
        seed=seed + 2000,
        max_episode_steps=cfg.run["max_episode_steps"],
    )
    cloned = time.perf_counter() - t0
    if clone.critic_steps:
        warm_up_critic(model, clone.critic_steps, callback)
    return {
        "settings": settings,
        "rounds": history,
        "clone_wall_time_s": cloned,
        "critic_steps": clone.critic_steps,
        "wall_time_s": time.perf_counter() - t0,
    }


def _init_path(source: str) -> Path:
    """The model file of ``init_from`` (a shipped model's name or a zip's path)."""
    from swarm_env.rl.policies import shipped_model_path, shipped_models

    path = shipped_model_path(source) if source in shipped_models() else Path(source)
    if not path.is_file():
        raise ConfigError(
            f"init_from: {source!r} is neither a shipped model ({', '.join(shipped_models())})"
            " nor a model file"
        )
    return path


def _start_from(model: Any, path: Path) -> None:
    """Load the policy (and optimizer) parameters of the model at ``path`` into ``model``:
    fine-tuning, e.g. on the robots with domain randomisation from a policy trained on
    the point masses."""
    try:
        model.set_parameters(str(path), exact_match=True, device="cpu")
    except (RuntimeError, KeyError, ValueError) as exc:
        raise ConfigError(
            f"init_from: {str(path)!r} does not fit this run's policy (its class and network "
            f"sizes must be the same): {exc}"
        ) from None


def train(
    algo: str,
    env_id: str,
    out: str | Path,
    *,
    steps: int | None = None,
    seed: int = 0,
    action_mode: str = "virtual",
    n_envs: int | None = None,
    config: str | Path | None = None,
    hyperparams: Mapping[str, Any] | None = None,
    progress: bool = True,
    torch_threads: int | None = None,
    verbose: int = 0,
) -> TrainResult:
    """Train ``algo`` on ``env_id`` and save model, statistics, logs and ``train.json``.

    Everything is checked (algorithm, env id, config file and keys, env keywords,
    steps, seed) before the first env is vectorised or any network is built.

    Parameters
    ----------
    algo : {"ppo", "sac"}
    env_id : {"EnergeticSwarmPointMass-v0", "EnergeticSwarm-v0"}
    out : path
        Output folder (created; files of an earlier run there are overwritten).
    steps : int, optional
        Environment steps to train for (default the section's ``n_timesteps``).
    seed : int
        Seeds the algorithm, the networks and env ``i`` (``seed + i``); the evaluation
        env uses ``seed + 1000``.
    action_mode : {"virtual", "residual"}
    n_envs : int, optional
        Parallel envs (overrides the config); more than one runs in a ``SubprocVecEnv``
        unless the config says ``vec_env: dummy``.
    config : path, optional
        Replaces the packaged ``configs/<algo>.yaml``.
    hyperparams : mapping, optional
        Keys merged over the section (run keys or algorithm arguments), checked alike.
    progress : bool
        SB3's progress bar (tqdm + rich).
    torch_threads : int, optional
        ``torch.set_num_threads`` (default the config's ``torch_threads``, else torch's).
    verbose : int
        SB3 verbosity.

    Returns
    -------
    TrainResult

    Raises
    ------
    ConfigError
        Unknown algorithm or env id, bad config file, key or value.
    ValueError, TypeError
        Bad steps or seed; env keywords the env rejects.
    """
    cfg = build_config(
        algo, env_id, action_mode, config=config, n_envs=n_envs, hyperparams=hyperparams
    )
    total = positive_int("steps", cfg.run["n_timesteps"] if steps is None else steps)
    seed = integer("seed", seed, 0)
    run = cfg.run
    init = None if run["init_from"] is None else _init_path(run["init_from"])
    # build one env first: the env checks its own keywords (a clear error, no training)
    probe = make_env(
        env_id,
        action_mode,
        env_kwargs=run["env_kwargs"],
        max_episode_steps=run["max_episode_steps"],
    )
    signature = env_signature(probe)
    probe.close()
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)

    import stable_baselines3
    import torch
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    from swarm_env.rl.callbacks import CurveCallback, info_logger, save_stats_callback

    threads = torch_threads if torch_threads is not None else run["torch_threads"]
    if threads is not None:
        torch.set_num_threads(int(threads))
    n = run["n_envs"]
    # the training wrapper sits below SB3's Monitor: rollout/ep_rew_mean is the training
    # reward; the evaluation env (eval/mean_reward, best model) has the env's own
    factory = _EnvFactory(
        env_id, action_mode, run["env_kwargs"], run["max_episode_steps"], run["training_wrapper"]
    )
    point_mass = env_id == "EnergeticSwarmPointMass-v0"
    if run["vec_env"] == "batched":
        from stable_baselines3.common.vec_env import VecMonitor

        from swarm_env.rl.vec_env import BatchedVecEnv

        venv = VecMonitor(
            BatchedVecEnv(
                n,
                {"action_mode": action_mode, **run["env_kwargs"]},
                max_episode_steps=run["max_episode_steps"],
                training_wrapper=run["training_wrapper"],
            )
        )
        venv.seed(seed)
        vec_name = "BatchedVecEnv"
    else:
        vec_cls = SubprocVecEnv if n > 1 and run["vec_env"] == "subproc" else DummyVecEnv
        venv = make_vec_env(factory, n_envs=n, seed=seed, vec_env_cls=vec_cls)
        vec_name = vec_cls.__name__
    eval_steps = run["eval_max_episode_steps"] or run["max_episode_steps"]
    norm = cfg.normalize
    if norm is not None:
        venv = VecNormalize(venv, **norm)
    best_stats = out_dir / "best_vecnormalize.pkl"
    for stale in ("best_model.zip", "best_vecnormalize.pkl"):
        (out_dir / stale).unlink(missing_ok=True)
    eval_freq = max(min(run["eval_freq"], total) // n, 1)
    eval_env = None
    if point_mass:  # learning curve with the comparison's metrics, on the batched env
        evals: Any = CurveCallback(
            {"action_mode": action_mode, **run["env_kwargs"]},
            out_dir,
            eval_freq=min(run["eval_freq"], total),
            n_episodes=run["n_eval_episodes"],
            seed=seed + 1000,
            max_steps=eval_steps,
            select=run["eval_select"],
            limits=run["eval_limits"],
        )
    else:
        eval_env = make_vec_env(
            _EnvFactory(env_id, action_mode, run["env_kwargs"], eval_steps),
            n_envs=1,
            seed=seed + 1000,
            vec_env_cls=DummyVecEnv,
        )
        if norm is not None:
            # evaluation sees the training statistics (synced by EvalCallback), raw rewards
            eval_env = VecNormalize(
                eval_env,
                training=False,
                norm_obs=norm["norm_obs"],
                norm_reward=False,
                clip_obs=norm.get("clip_obs", 10.0),
            )
        evals = EvalCallback(
            eval_env,
            n_eval_episodes=run["n_eval_episodes"],
            eval_freq=eval_freq,
            best_model_save_path=str(out_dir),
            log_path=str(out_dir / "eval"),
            deterministic=True,
            verbose=0,
            callback_on_new_best=save_stats_callback(best_stats) if norm else None,
        )
    callbacks = [
        evals,
        CheckpointCallback(
            save_freq=max(run["checkpoint_freq"] // n, 1),
            save_path=str(out_dir / "checkpoints"),
            name_prefix="model",
            save_vecnormalize=norm is not None,
        ),
        info_logger(every=max(min(1000, total // 10), 1)),
    ]
    from swarm_env.rl.networks import POLICIES

    model = algo_class(cfg.algo)(
        POLICIES.get(run["policy"], run["policy"]),
        venv,
        seed=seed,
        device="cpu",
        tensorboard_log=str(out_dir / "tb"),
        verbose=verbose,
        **_resolve_hyperparams(cfg.hyperparams),
    )
    meta = {
        "format": META_FORMAT,
        "algo": cfg.algo,
        "env_id": env_id,
        "action_mode": action_mode,
        "env_kwargs": run["env_kwargs"],
        "max_episode_steps": run["max_episode_steps"],
        "normalize": norm is not None,
        "seed": seed,
        "signature": signature,
    }
    setattr(model, META_KEY, meta)  # saved in every zip (SB3 stores JSON-able attributes)
    if init is not None:
        meta["init_from"] = run["init_from"]
        _start_from(model, init)
    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    t0 = time.perf_counter()
    pretrain_log: dict[str, Any] | None = None
    try:
        if run["pretrain"] is not None:
            pretrain_log = _pretrain(model, cfg, seed, CallbackList(callbacks))
        remaining = total - model.num_timesteps
        if remaining > 0:
            model.learn(
                total_timesteps=remaining,
                callback=CallbackList(callbacks),
                progress_bar=progress,
                tb_log_name=cfg.algo,
                reset_num_timesteps=model.num_timesteps == 0,
            )
        if point_mass:
            evals.evaluate()  # the final model is on the curve too
        wall = time.perf_counter() - t0
        model_path = out_dir / "model.zip"
        model.save(str(model_path))
        if norm is not None:
            model.get_vec_normalize_env().save(str(out_dir / "vecnormalize.pkl"))
    finally:
        venv.close()
        if eval_env is not None:
            eval_env.close()
    best_path = out_dir / "best_model.zip"
    if point_mass:
        timesteps = [int(r["timesteps"]) for r in evals.rows]
        means = [float(r["return"]) for r in evals.rows]
        best_i = evals.best_index
    else:
        timesteps = [int(t) for t in evals.evaluations_timesteps]
        means = [float(np.mean(r)) for r in evals.evaluations_results]
        best_i = int(np.argmax(means)) if means else None
    summary = {
        "algo": cfg.algo,
        "env_id": env_id,
        "action_mode": action_mode,
        "seed": seed,
        "steps_requested": total,
        "num_timesteps": int(model.num_timesteps),
        "n_envs": n,
        "vec_env": vec_name,
        "wall_time_s": wall,
        "steps_per_s": model.num_timesteps / wall if wall > 0 else None,
        "started_at": started,
        "config": cfg.to_dict(),
        "config_file": cfg.source,
        "env_signature": signature,
        "normalize": norm,
        "evaluations": {"timesteps": timesteps, "mean_return": means},
        # training episodes (shaped reward, training limits), last 100 at each record
        "training_history": callbacks[2].history,
        "learning_curve": evals.rows if point_mass else None,
        "expert_on_eval_episodes": evals.expert_means if point_mass else None,
        "pretrain": pretrain_log,
        "best_mean_return": means[best_i] if best_i is not None else None,
        "best_timestep": timesteps[best_i] if best_i is not None else None,
        "files": {
            "model": "model.zip",
            "vecnormalize": "vecnormalize.pkl" if norm is not None else None,
            "best_model": "best_model.zip" if best_path.exists() else None,
            "best_vecnormalize": best_stats.name if best_stats.exists() else None,
            "checkpoints": "checkpoints",
            "tensorboard": "tb",
        },
        "machine": {
            "cpu_count": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "platform": platform.platform(),
        },
        "versions": {
            "stable_baselines3": stable_baselines3.__version__,
            "torch": torch.__version__,
            "numpy": np.__version__,
        },
    }
    (out_dir / "train.json").write_text(json.dumps(summary, indent=2) + "\n")
    return TrainResult(out_dir, model_path, best_path if best_path.exists() else None, summary)
