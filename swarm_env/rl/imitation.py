"""Behaviour cloning of the sliding controller into an SB3 policy (DAgger), critic warm-up.

The expert is a function of the observation (:class:`~swarm_env.ExpertPolicy`), so any
visited state can be labelled with its action. :func:`clone_expert` runs the batched
point-mass env for ``rounds`` rounds: in round ``k`` each step's action is the expert's
with probability ``expert_fraction ** k`` and the learner's (its deterministic mean)
otherwise, every visited observation is labelled with the expert's action and added to
the data set, and the policy's action mean is fitted to the labels by weighted least
squares (Adam, ``epochs`` passes over all data so far). Round 0 is plain behaviour
cloning; the later rounds put the learner's own mistakes in the data (DAgger, Ross et
al. 2011). The env keeps running across rounds (autoreset), so the data spans whole
episodes. :func:`warm_up_critic` then trains only the value function with PPO's own
updates, so that fine-tuning does not start from a random critic.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from swarm_env.envs.expert import ExpertPolicy
from swarm_env.envs.vector import PointMassVectorEnv
from swarm_env.errors import InvalidTypeError, InvalidValueError

__all__ = ["CloneConfig", "clone_expert", "fit_layer_path", "policy_actions", "warm_up_critic"]


@dataclass(frozen=True)
class CloneConfig:
    """Settings of :func:`clone_expert` (the ``pretrain`` section of a config).

    Attributes
    ----------
    rounds : int
        DAgger rounds; round 0 rolls out the expert alone.
    n_envs : int
        Swarms stepped together.
    steps : int
        Steps per swarm per round.
    epochs : int
        Passes over the data set after each round.
    batch_size : int
    learning_rate : float
        Adam's, decayed linearly to 10 % over the rounds.
    expert_fraction : float
        In round k the expert acts with probability ``expert_fraction ** k``.
    action_weights : sequence of float, optional
        Per action entry weight of the squared error (default ones).
    polish_epochs : int
        Extra passes over all data after the last round, at ``polish_learning_rate``.
    polish_learning_rate : float
    refit_head : bool
        Finally solve the linear action head by weighted least squares on all data
        (float64 normal equations with a small ridge): the exact optimum of the last
        layer for the learned features, without Adam's step-size jitter.
    layer_fit : bool
        Instead of Adam, after each round solve the action mean as a linear function of
        the observation (:func:`fit_layer_path`, a ``SkipMlpPolicy``'s linear path; the
        MLP's columns of the head are zero): per action entry, least squares on the
        samples inside that entry's boundary layer, where the labels are linear in the
        observation. Outside the layers the learner is that linear map, clipped to the
        action bounds.
    layer_entries : sequence of int, optional
        The action entries ``layer_fit`` fits (default all). The others are fitted by
        Adam as without ``layer_fit`` (the MLP and their rows of the head).
    critic_steps : int
        PPO steps with the actor frozen after cloning (0: none).
    """

    rounds: int = 6
    n_envs: int = 64
    steps: int = 900
    epochs: int = 6
    batch_size: int = 2048
    learning_rate: float = 1e-3
    expert_fraction: float = 0.5
    action_weights: Sequence[float] | None = None
    polish_epochs: int = 0
    polish_learning_rate: float = 1e-4
    refit_head: bool = False
    layer_fit: bool = False
    layer_entries: Sequence[int] | None = None
    critic_steps: int = 0


def policy_actions(policy: Any, obs: np.ndarray) -> np.ndarray:
    """The deterministic actions of an SB3 policy on a batch of observations (clipped)."""
    action, _ = policy.predict(obs, deterministic=True)
    return np.asarray(action, dtype=np.float32)


def _fit(policy: Any, obs: np.ndarray, target: np.ndarray, cfg: CloneConfig, lr: float,
         rng: np.random.Generator, epochs: int | None = None) -> float:  # fmt: skip
    """``epochs`` (default ``cfg.epochs``) passes of weighted least squares on the policy's
    action mean; the last batch's loss."""
    import torch

    params = [p for p in policy.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=lr)
    weights = torch.as_tensor(
        np.ones(target.shape[1]) if cfg.action_weights is None else cfg.action_weights,
        dtype=torch.float32,
    )
    obs_t = torch.as_tensor(obs)
    target_t = torch.as_tensor(target)
    loss_value = float("nan")
    policy.set_training_mode(True)
    for _ in range(cfg.epochs if epochs is None else epochs):
        order = torch.as_tensor(rng.permutation(len(obs)))
        for start in range(0, len(obs), cfg.batch_size):
            idx = order[start : start + cfg.batch_size]
            dist = policy.get_distribution(obs_t[idx])
            mean = dist.distribution.mean
            loss = (weights * (mean - target_t[idx]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            loss_value = float(loss.detach())
    policy.set_training_mode(False)
    return loss_value


def clone_expert(
    model: Any,
    env_kwargs: Mapping[str, Any],
    cfg: CloneConfig,
    *,
    seed: int,
    max_episode_steps: int | None = None,
) -> list[dict[str, float]]:
    """Fit ``model.policy`` to the expert by DAgger on the batched point-mass env.

    Parameters
    ----------
    model : stable_baselines3 PPO
        Its policy's action mean is trained (virtual action mode).
    env_kwargs : mapping
        Point-mass env keywords (``action_mode`` must be ``"virtual"``).
    cfg : CloneConfig
    seed : int
        Env seeds ``seed + i``; the mixing and shuffling generator.
    max_episode_steps : int, optional

    Returns
    -------
    list of dict
        Per round: samples so far, training loss, RMS action error of the learner on
        this round's data before fitting, wall time.
    """
    kwargs = dict(env_kwargs)
    if max_episode_steps is not None:
        kwargs["max_episode_steps"] = int(max_episode_steps)
    env = PointMassVectorEnv(cfg.n_envs, **kwargs)
    if env.action_mode != "virtual":
        raise InvalidValueError("behaviour cloning of the expert needs action_mode='virtual'")
    expert = ExpertPolicy(env)
    rng = np.random.default_rng([seed, 0xB0C])
    obs, _ = env.reset(seed=seed)
    data_obs: list[np.ndarray] = []
    data_act: list[np.ndarray] = []
    history = []
    t0 = time.perf_counter()
    for k in range(cfg.rounds):
        beta = cfg.expert_fraction**k
        round_obs = np.empty((cfg.steps, cfg.n_envs, obs.shape[1]), dtype=np.float32)
        round_act = np.empty((cfg.steps, cfg.n_envs, env.single_action_space.shape[0]), np.float32)
        for step in range(cfg.steps):
            label, _ = expert.predict(obs)
            round_obs[step], round_act[step] = obs, label
            if beta >= 1.0:
                action = label
            else:
                action = policy_actions(model.policy, obs) if k else label
                use_expert = rng.uniform(size=cfg.n_envs) < beta
                action[use_expert] = label[use_expert]
            obs, _, _, _, _ = env.step(action)
        flat_obs = round_obs.reshape(-1, obs.shape[1])
        flat_act = round_act.reshape(-1, round_act.shape[2])
        before = policy_actions(model.policy, flat_obs)
        data_obs.append(flat_obs)
        data_act.append(flat_act)
        lr = cfg.learning_rate * (1.0 - 0.9 * k / max(cfg.rounds - 1, 1))
        all_obs, all_act = np.concatenate(data_obs), np.concatenate(data_act)
        n_act = all_act.shape[1]
        linear: Sequence[int] = ()
        if cfg.layer_fit:
            linear = range(n_act) if cfg.layer_entries is None else cfg.layer_entries
        fitted = len(set(linear))
        if fitted < n_act:  # Adam on the other entries (the linear ones weigh 0)
            weights = np.ones(n_act) if cfg.action_weights is None else np.array(cfg.action_weights)
            weights[list(linear)] = 0.0
            adam_cfg = replace(cfg, action_weights=[float(w) for w in weights])
            loss = _fit(model.policy, all_obs, all_act, adam_cfg, lr, rng)
        if linear:
            rms = fit_layer_path(model.policy, all_obs, all_act, env.expert_spec.layout.sliding,
                                 entries=linear)  # fmt: skip
            if fitted == n_act:
                loss = float(np.mean(np.square(rms)))
        history.append(
            {
                "round": k,
                "samples": len(all_obs),
                "loss": loss,
                "action_rmse_before_fit": float(np.sqrt(np.mean((before - flat_act) ** 2))),
                "wall_time_s": time.perf_counter() - t0,
            }
        )
    env.close()
    if cfg.polish_epochs:
        loss = _fit(model.policy, all_obs, all_act, cfg, cfg.polish_learning_rate, rng,
                    cfg.polish_epochs)  # fmt: skip
        history.append(
            {
                "round": "polish",
                "samples": len(all_obs),
                "loss": loss,
                "wall_time_s": time.perf_counter() - t0,
            }
        )
    if cfg.refit_head:
        residual = refit_action_head(model.policy, all_obs, all_act)
        history.append(
            {
                "round": "refit_head",
                "samples": len(all_obs),
                "action_rmse": residual,
                "wall_time_s": time.perf_counter() - t0,
            }
        )
    return history


def refit_action_head(
    policy: Any, obs: np.ndarray, target: np.ndarray, ridge: float = 1e-8
) -> list[float]:
    """Least-squares refit of the policy's linear action head on ``(obs, target)``.

    The actor's latent features ``h(obs)`` stay; ``action_net`` becomes the solution of
    ``min |[h, 1] W - target|^2 + ridge |W|^2`` per action entry (float64).

    Returns
    -------
    list of float
        RMS error per action entry after the refit.
    """
    import torch

    with torch.no_grad():
        obs_t = torch.as_tensor(obs)
        features = policy.extract_features(obs_t, policy.pi_features_extractor)
        latent = policy.mlp_extractor.forward_actor(features).double().numpy()
    design = np.hstack([latent, np.ones((len(latent), 1))])
    gram = design.T @ design
    gram[np.diag_indices_from(gram)] += ridge * len(design)
    coef = np.linalg.solve(gram, design.T @ target.astype(np.float64))
    head = policy.action_net
    with torch.no_grad():
        head.weight.copy_(torch.as_tensor(coef[:-1].T, dtype=head.weight.dtype))
        head.bias.copy_(torch.as_tensor(coef[-1], dtype=head.bias.dtype))
    err = design @ coef - target
    return [float(v) for v in np.sqrt(np.mean(err**2, axis=0))]


def fit_layer_path(
    policy: Any, obs: np.ndarray, target: np.ndarray, sliding: slice,
    entries: Sequence[int] | None = None,
) -> list[float]:  # fmt: skip
    """Fit a ``SkipMlpPolicy``'s action mean as a linear map of the observation.

    Per action entry ``c``, the head's observation columns and bias solve the least
    squares ``[obs, 1] w = target[:, c]`` (float64) over the samples inside entry ``c``'s
    boundary layer (``|obs[:, sliding][:, c]| < 1``: the sliding entries are s / eps)
    whose label is not at the action bound; the head's MLP columns are set to zero. Only
    the rows of ``entries`` (default all) change.

    Returns
    -------
    list of float
        RMS error per fitted action entry on its in-layer samples.
    """
    import torch

    n_obs = obs.shape[1]
    head = policy.action_net
    with torch.no_grad():
        probe = torch.as_tensor(obs[:8])
        latent = policy.mlp_extractor.forward_actor(
            policy.extract_features(probe, policy.pi_features_extractor)
        )
    if latent.shape[1] < n_obs or not torch.equal(latent[:, -n_obs:], probe):
        raise InvalidTypeError("fit_layer_path needs a policy whose head reads the observation "
                        "last in its latent (SkipMlpPolicy)")  # fmt: skip
    inside = (np.abs(obs[:, sliding]) < 1.0) & (np.abs(target) < 1.0)
    with torch.no_grad():
        weight = head.weight.detach().double().numpy().copy()
        bias = head.bias.detach().double().numpy().copy()
    rms = []
    for c in range(target.shape[1]) if entries is None else entries:
        weight[c] = 0.0
        rows = inside[:, c]
        design = np.hstack([obs[rows].astype(np.float64), np.ones((int(rows.sum()), 1))])
        coef, *_ = np.linalg.lstsq(design, target[rows, c].astype(np.float64), rcond=None)
        weight[c, -n_obs:], bias[c] = coef[:-1], coef[-1]
        rms.append(float(np.sqrt(np.mean((design @ coef - target[rows, c]) ** 2))))
    with torch.no_grad():
        head.weight.copy_(torch.as_tensor(weight, dtype=head.weight.dtype))
        head.bias.copy_(torch.as_tensor(bias, dtype=head.bias.dtype))
    return rms


def warm_up_critic(model: Any, steps: int, callback: Any = None) -> None:
    """Run ``steps`` of PPO with the actor frozen (only the value function learns)."""
    policy = model.policy
    actor = [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters()]
    actor.append(policy.log_std)
    for p in actor:
        p.requires_grad_(False)
    try:
        model.learn(total_timesteps=steps, callback=callback, reset_num_timesteps=False)
    finally:
        for p in actor:
            p.requires_grad_(True)
