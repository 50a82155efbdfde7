"""The trained models shipped in agents/models: they load, evaluate and meet their targets."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from swarm_env.cli import main

ROOT = Path(__file__).resolve().parents[1]
POINT = "EnergeticSwarmPointMass-v0"
MODELS = ROOT / "agents" / "models"
VIRTUAL = MODELS / "ppo-pointmass-virtual.zip"
RESIDUAL = MODELS / "ppo-pointmass-residual.zip"
RANDOMIZED = MODELS / "ppo-robots-randomized-residual.zip"
#: paired episodes of the check: seeds 100-103 (the first of the documented 20)
SEED, EPISODES = 100, 4


@pytest.fixture(scope="module")
def paired(tmp_path_factory):
    """The expert and both shipped models on the same 4 full episodes (compare)."""
    from swarm_env.rl.evaluate import compare

    out = tmp_path_factory.mktemp("shipped")
    res = compare(
        POINT, ["expert", str(VIRTUAL), str(RESIDUAL)], out,
        episodes=EPISODES, seed=SEED, plot=False, transfer=False,
    )  # fmt: skip
    return {label: recs for label, recs in res.records.items()}


def _mean(records, key: str) -> float:
    return float(np.mean([r.metrics[key] for r in records]))


def test_models_are_small_and_carry_their_training_metadata():
    from swarm_env.rl.policies import read_model_meta

    for path, mode in ((VIRTUAL, "virtual"), (RESIDUAL, "residual")):
        assert path.stat().st_size < 5 * 2**20, path
        meta = read_model_meta(path)
        assert meta["algo"] == "ppo" and meta["action_mode"] == mode
        assert meta["env_id"] == POINT and not meta["normalize"]  # no statistics file needed


def test_randomized_model_was_fine_tuned_on_the_faulty_robots():
    """The domain-randomised policy: trained on the robot env with the fault preset, from
    the shipped residual model, and the same observation and action as that model."""
    from swarm_env.rl.policies import read_model_meta

    assert RANDOMIZED.stat().st_size < 5 * 2**20
    meta = read_model_meta(RANDOMIZED)
    assert (meta["algo"], meta["action_mode"], meta["env_id"]) == (
        "ppo",
        "residual",
        "EnergeticSwarm-v0",
    )
    assert meta["env_kwargs"]["domain_randomization"] is True and not meta["normalize"]
    assert meta["init_from"] == "ppo-pointmass-residual"
    base = read_model_meta(RESIDUAL)["signature"]
    sig = meta["signature"]
    assert sig["observation_names"] == base["observation_names"]
    assert sig["action_shape"] == base["action_shape"] == [4]


@pytest.mark.slow
def test_pure_policy_meets_its_target(paired):
    """No expert at run time: held near what it measures (0.998x center, 1.08x T, 1.01x
    J on seeds 100-119): center RMSE <= 1.05x, T and J errors <= 1.3x the expert's
    (means over the paired episodes), no termination."""
    expert, model = paired["expert"], paired[str(VIRTUAL)]
    assert not any(r.metrics["terminated"] for r in model)
    assert _mean(model, "center_rmse") <= 1.05 * _mean(expert, "center_rmse")
    assert _mean(model, "temperature_error") <= 1.3 * _mean(expert, "temperature_error")
    assert _mean(model, "potential_error") <= 1.3 * _mean(expert, "potential_error")


@pytest.mark.slow
def test_residual_policy_meets_its_target(paired):
    """The residual policy: center RMSE below the expert's, T and J errors <= 2x, effort
    no more than 1 % above, no termination (the issue's 20 % effort cut is not reachable
    on this task: the tracking floor is 8.4 % below the expert, and a residual inside the
    sliding gains does not change the effort; docs/rl.md)."""
    expert, model = paired["expert"], paired[str(RESIDUAL)]
    assert not any(r.metrics["terminated"] for r in model)
    assert _mean(model, "center_rmse") < _mean(expert, "center_rmse")
    assert _mean(model, "temperature_error") <= 2.0 * _mean(expert, "temperature_error")
    assert _mean(model, "potential_error") <= 2.0 * _mean(expert, "potential_error")
    assert _mean(model, "effort") <= 1.01 * _mean(expert, "effort")


@pytest.mark.slow
def test_randomized_model_keeps_the_center_closer_under_faults(tmp_path):
    """On the robots with the fault preset, paired with the expert (seed 200, the first of
    the documented held-out comparison, where it is 0.7-1.6 mm closer on each of 10
    episodes): a closer center, T error within 2x, no collision, no termination."""
    from swarm_env.rl.evaluate import compare

    res = compare(
        "EnergeticSwarm-v0", ["expert", str(RANDOMIZED)], tmp_path, episodes=1, seed=200,
        env_kwargs={"domain_randomization": True}, plot=False, transfer=False,
    )  # fmt: skip
    expert, model = res.records["expert"], res.records[str(RANDOMIZED)]
    assert not model[0].metrics["terminated"] and model[0].metrics["collisions"] == 0
    assert _mean(model, "center_rmse") < _mean(expert, "center_rmse")
    assert _mean(model, "temperature_error") <= 2.0 * _mean(expert, "temperature_error")


@pytest.mark.slow
def test_compare_command_from_a_checkout(tmp_path, monkeypatch):
    """The documented command: one comparison.csv row per policy, named by its file."""
    monkeypatch.chdir(ROOT)
    rc = main([
        "compare", "--env", POINT, "--policies",
        "expert,agents/models/ppo-pointmass-virtual.zip,agents/models/ppo-pointmass-residual.zip",
        "--episodes", "2", "--seed", "7", "--out", str(tmp_path), "--quiet",
    ])  # fmt: skip
    assert rc == 0
    with (tmp_path / "comparison.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["policy"] for r in rows] == [
        "expert",
        "agents/models/ppo-pointmass-virtual.zip",
        "agents/models/ppo-pointmass-residual.zip",
    ]
    for row in rows:
        assert float(row["center_rmse"]) > 0.0 and float(row["effort"]) > 0.0


def test_shipped_models_are_found_by_name():
    """Outside a checkout the models are package data: named, not given by path."""
    from swarm_env.rl.policies import parse_policies, shipped_model_path, shipped_models

    assert shipped_models() == [
        "ppo-pointmass-residual",
        "ppo-pointmass-virtual",
        "ppo-robots-randomized-residual",
    ]
    for path in (VIRTUAL, RESIDUAL, RANDOMIZED):
        found = shipped_model_path(path.stem)
        assert found.name == path.name and found.read_bytes() == path.read_bytes()
    specs = parse_policies("expert,ppo-pointmass-virtual,ppo-pointmass-residual")
    assert [(s.label, s.kind, s.action_mode) for s in specs[1:]] == [
        ("ppo-pointmass-virtual", "model", "virtual"),
        ("ppo-pointmass-residual", "model", "residual"),
    ]
    with pytest.raises(ValueError, match=r"a shipped model \['ppo-pointmass-residual'"):
        parse_policies("ppo-pointmass")
    with pytest.raises(ValueError, match="shipped model must be one of"):
        shipped_model_path("ppo-pointmass")


@pytest.mark.slow
def test_compare_on_the_randomized_robot_env(tmp_path, capsys):
    """``compare --randomize`` evaluates on the faults' preset: the episodes differ from the
    same seeds without it (the faults are drawn), and the point-mass env refuses it."""
    base = ["compare", "--env", "EnergeticSwarm-v0", "--policies", "expert", "--episodes", "1",
            "--steps", "90", "--no-transfer", "--quiet"]  # fmt: skip
    assert main([*base, "--out", str(tmp_path / "plain")]) == 0
    assert main([*base, "--randomize", "--out", str(tmp_path / "rand")]) == 0
    rows = {}
    for name in ("plain", "rand"):
        with (tmp_path / name / "comparison.csv").open() as fh:
            rows[name] = next(csv.DictReader(fh))
    assert rows["plain"]["center_rmse"] != rows["rand"]["center_rmse"]
    rc = main(["compare", "--env", POINT, "--policies", "expert", "--episodes", "1", "--steps",
               "5", "--randomize", "--out", str(tmp_path / "pm"), "--quiet"])  # fmt: skip
    assert rc == 2 and "unknown make option(s) ['domain_randomization']" in capsys.readouterr().err


def test_training_can_start_from_a_shipped_model():
    """``init_from``: the new model's policy is the shipped one, parameter for parameter;
    a policy of another shape or a missing model is refused with a message."""
    import torch
    from stable_baselines3 import PPO

    from swarm_env.errors import ConfigError
    from swarm_env.rl.envs import make_env
    from swarm_env.rl.networks import POLICIES
    from swarm_env.rl.train import _init_path, _start_from

    path = _init_path("ppo-pointmass-residual")
    assert path == RESIDUAL.resolve() or path.samefile(RESIDUAL)
    with pytest.raises(ConfigError, match="ppo-pointmass-virtual"):  # lists the shipped
        _init_path("no-such-model")
    env = make_env(POINT, "residual")
    try:
        arch = {"net_arch": {"pi": [64, 64], "vf": [256, 256]}, "log_std_init": -2.5}
        model = PPO(POLICIES["CenterResidualPolicy"], env, policy_kwargs=arch, device="cpu")
        _start_from(model, path)
        shipped = PPO.load(str(path), device="cpu").policy.state_dict()
        for key, value in model.policy.state_dict().items():
            assert torch.equal(value, shipped[key]), key
        small = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, device="cpu")
        with pytest.raises(ConfigError, match="does not fit"):
            _start_from(small, path)
    finally:
        env.close()
