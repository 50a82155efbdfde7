"""Data of the RL baselines (installed as ``swarm_env.agents``): the YAML hyperparameters.

No code lives here; the RL code is :mod:`swarm_env.rl`.
"""
