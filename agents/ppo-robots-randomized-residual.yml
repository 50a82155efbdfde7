# The residual policy fine-tuned on the robots under the fault preset: the shipped
# agents/models/ppo-pointmass-residual.zip (trained on the point masses, no faults) goes on
# learning on EnergeticSwarm-v0 with domain_randomization=True (sensor noise, actuation
# delay, friction and mass spread drawn per episode: docs/robustness.md), the same policy,
# reward and networks, a smaller step size. Same format as ppo.yml; see agents/README.md.

EnergeticSwarm-v0:
  n_timesteps: 100000
  n_envs: 2
  vec_env: subproc
  policy: CenterResidualPolicy   # the action mean's T and J entries are zero
  normalize: false
  init_from: ppo-pointmass-residual
  env_kwargs:
    domain_randomization: true
    reward_weights: {center: 1000.0, temperature: 10.0, potential: 100.0, effort: 1.0e-4}
  eval_freq: 25000
  n_eval_episodes: 2
  checkpoint_freq: 50000
  n_steps: 512
  batch_size: 256
  n_epochs: 5
  learning_rate: 1.0e-5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.1
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: 0.02
  policy_kwargs: {net_arch: {pi: [64, 64], vf: [256, 256]}, log_std_init: -2.5}
