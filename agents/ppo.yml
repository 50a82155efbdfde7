# PPO hyperparameters, one section per env id (rl-baselines3-zoo layout).
# Run keys: n_timesteps, n_envs, policy, vec_env, normalize, env_kwargs,
# max_episode_steps, training_wrapper, eval_freq, n_eval_episodes,
# eval_max_episode_steps, checkpoint_freq, torch_threads, pretrain, eval_select,
# eval_limits; every other key is a stable_baselines3.PPO argument.
# `action_mode_overrides` merges a sub-section for one action mode. Checked by
# swarm_env/rl/config.py; see docs/rl.md. rl-baselines3-zoo reads rl-zoo3-ppo.yml.

EnergeticSwarmPointMass-v0:
  n_timesteps: 1000000
  n_envs: 32                     # PointMassVectorEnv: 32 swarms stepped as arrays
  vec_env: batched
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: true}
  # training only: +5 per step alive; -100 and the end 3 m off the circle or far off T, J
  training_wrapper:
    alive_bonus: 5.0
    limit_penalty: 100.0
    max_center_error: 3.0
    max_temperature_error: 3.0
    max_potential_error: 1.5
  eval_freq: 100000
  n_eval_episodes: 16            # full episodes on the batched env, seeds seed + 1000 ...
  checkpoint_freq: 250000
  n_steps: 128                   # 128 x 32 envs = 4096 steps per rollout
  batch_size: 128
  n_epochs: 10
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: {net_arch: [64, 64], log_std_init: -1.0}
  action_mode_overrides:
    residual:                    # zero action = the expert: explore little around it
      policy_kwargs: {log_std_init: -2.0}

EnergeticSwarm-v0:
  n_timesteps: 50000
  n_envs: 1                      # ~250 steps/s per env; PyBullet worlds are heavy
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: true}
  training_wrapper:
    alive_bonus: 5.0
    limit_penalty: 100.0
    max_center_error: 3.0
    max_temperature_error: 3.0
    max_potential_error: 1.5
  eval_freq: 10000
  n_eval_episodes: 1
  checkpoint_freq: 25000
  n_steps: 1024
  batch_size: 128
  n_epochs: 10
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: {net_arch: [64, 64], log_std_init: -1.0}
  action_mode_overrides:
    residual:
      policy_kwargs: {log_std_init: -2.0}
