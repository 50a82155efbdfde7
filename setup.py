"""The package list, found: every package under swarm_env/ plus the data folders that
pyproject.toml maps into it (its ``[tool.setuptools.package-dir]``). The rest of the
build configuration is in pyproject.toml."""

from setuptools import find_packages, setup

setup(
    packages=[
        *find_packages(include=["swarm_env", "swarm_env.*"]),
        "swarm_env.assets",  # assets/
        "swarm_env.agents",  # agents/ (YAML files and models/*.zip)
    ]
)
