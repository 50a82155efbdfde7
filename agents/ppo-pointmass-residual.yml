# The shipped residual policy agents/models/ppo-pointmass-residual.zip: PPO adding a
# correction to the center channels of the sliding controller's nu (zero action = the
# expert; T and J keep the laws' nu), trained on a reward that prices the center error
# high (a residual within the sliding gains cannot change the effort: docs/rl.md).
# Same format as ppo.yml; see agents/README.md.

EnergeticSwarmPointMass-v0:
  n_timesteps: 600000
  n_envs: 32
  vec_env: batched
  policy: CenterResidualPolicy   # the action mean's T and J entries are zero
  normalize: false
  env_kwargs:
    # tracking priced high: the residual can only pay off in tracking (docs/rl.md)
    reward_weights: {center: 1000.0, temperature: 10.0, potential: 100.0, effort: 1.0e-4}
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
