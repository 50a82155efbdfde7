# The shipped residual policy agents/models/ppo-pointmass-residual.zip: PPO adding a
# correction to the sliding controller's nu (zero action = the expert), trained on a
# reward that prices tracking errors against effort at the trade-off of the residual
# target. Same format as ppo.yml; see agents/README.md and docs/rl.md.

EnergeticSwarmPointMass-v0:
  n_timesteps: 1500000
  n_envs: 32
  vec_env: batched
  policy: MlpPolicy
  normalize: false
  env_kwargs:
    # 1e-6 effort per center error^2: 20 % effort is worth a 10 % larger center RMSE
    reward_weights: {center: 100.0, temperature: 10.0, potential: 100.0, effort: 1.0e-4}
  eval_freq: 100000
  n_eval_episodes: 16
  eval_select: targets
  eval_limits: {center_rmse: 1.05, temperature_error: 1.7, potential_error: 1.7}
  checkpoint_freq: 250000
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  learning_rate: 3.0e-5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.1
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: 0.02
  policy_kwargs: {net_arch: {pi: [64, 64], vf: [256, 256]}, log_std_init: -2.5}
