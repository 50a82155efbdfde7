"""Speed benchmarks of swarm_env, run from a checkout: ``python -m benchmarks``.

Each prints ratios measured in one run (our code against the bare engine or the simplest
method). Not installed with the package.
"""
