# The shipped pure policy agents/models/ppo-pointmass-virtual.zip (no expert at run time):
# behaviour cloning of the sliding controller (DAgger on the batched env) into a policy
# linear in the observation (least squares on the labels inside the boundary layers,
# clipped to the action bounds), then a critic warm-up. PPO fine-tuning did not improve
# on cloning (docs/rl.md), so the run stops after the warm-up. Same format as ppo.yml;
# see agents/README.md and docs/rl.md.

EnergeticSwarmPointMass-v0:
  n_timesteps: 100000            # PPO steps, the critic warm-up included (only it)
  n_envs: 32
  vec_env: batched               # PointMassVectorEnv: 32 swarms stepped as arrays
  policy: SkipMlpPolicy          # MLP + linear path; layer_fit leaves only the linear path
  normalize: false               # the observation is scaled by the env (O(1) entries)
  training_wrapper: {reward_scale: 10.0}
  pretrain:
    rounds: 8                    # DAgger rounds; round 0: the expert acts alone
    n_envs: 64
    steps: 900                   # per swarm and round (the env runs on across rounds)
    expert_fraction: 0.5
    epochs: 10
    batch_size: 2048
    learning_rate: 1.0e-3
    action_weights: [1.0, 1.0, 10.0, 300.0]
    layer_fit: true
    layer_entries: [2, 3]
    critic_steps: 100000
  eval_freq: 100000
  n_eval_episodes: 16            # seeds seed + 1000 ... (not the reported ones)
  eval_select: targets           # best return among evaluations within these ratios
  # PPO steps that let J drift are not kept (the reward hardly sees J errors of 0.01 m^2)
  eval_limits: {center_rmse: 1.3, temperature_error: 1.7, potential_error: 2.0}
  checkpoint_freq: 250000
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  learning_rate: 3.0e-6
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.1
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: 0.02
  policy_kwargs: {net_arch: {pi: [256, 256], vf: [256, 256]}, log_std_init: -3.5}
