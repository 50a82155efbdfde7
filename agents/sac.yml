# SAC hyperparameters, one section per env id (rl-baselines3-zoo layout); run keys as
# in ppo.yml, every other key is a stable_baselines3.SAC argument. See docs/rl.md.

EnergeticSwarmPointMass-v0:
  n_timesteps: 60000
  n_envs: 1
  vec_env: batched               # one swarm; the gradient steps are the cost
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: false}
  training_wrapper:
    alive_bonus: 5.0
    limit_penalty: 100.0
    max_center_error: 3.0
    max_temperature_error: 3.0
    max_potential_error: 1.5
  eval_freq: 10000
  n_eval_episodes: 16
  checkpoint_freq: 20000
  learning_rate: 3.0e-4
  buffer_size: 200000
  learning_starts: 2000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto
  policy_kwargs: {net_arch: [64, 64], log_std_init: -1.0}
  action_mode_overrides:
    residual:
      policy_kwargs: {log_std_init: -2.0}

EnergeticSwarm-v0:
  n_timesteps: 30000
  n_envs: 1
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: false}
  training_wrapper:
    alive_bonus: 5.0
    limit_penalty: 100.0
    max_center_error: 3.0
    max_temperature_error: 3.0
    max_potential_error: 1.5
  eval_freq: 10000
  n_eval_episodes: 1
  checkpoint_freq: 25000
  learning_rate: 3.0e-4
  buffer_size: 100000
  learning_starts: 2000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto
  policy_kwargs: {net_arch: [64, 64], log_std_init: -1.0}
