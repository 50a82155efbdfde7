# PPO from scratch on the point-mass env in rl-baselines3-zoo's own format:
#   python -m rl_zoo3.train --algo ppo --env EnergeticSwarmPointMass-v0 \
#       --gym-packages swarm_env -conf agents/rl-zoo3-ppo.yml
# The same hyperparameters and training wrapper as the EnergeticSwarmPointMass-v0
# section of ppo.yml (which `energetic-swarm train` reads); the zoo runs them on its own
# DummyVecEnv of single envs.

EnergeticSwarmPointMass-v0:
  n_timesteps: !!float 2e6
  n_envs: 2
  policy: MlpPolicy
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  env_wrapper:
    - swarm_env.rl.envs.TrainingWrapper:
        alive_bonus: 5.0
        limit_penalty: 100.0
        max_center_error: 3.0
        max_temperature_error: 3.0
        max_potential_error: 1.5
  n_steps: 1024
  batch_size: 128
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-1.0)"
