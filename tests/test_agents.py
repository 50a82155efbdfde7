"""RL baselines (swarm_env.rl): configs, training, paired comparison, transfer, grids, video."""

from __future__ import annotations

import csv
import inspect
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from swarm_env.cli import main
from swarm_env.rl.config import ALGO_KEYS, ALGOS, ENV_IDS, ConfigError, load_config

ROOT = Path(__file__).resolve().parents[1]
POINT = "EnergeticSwarmPointMass-v0"
ROBOT = "EnergeticSwarm-v0"
#: a PPO that trains in seconds (the packaged budget is for docs/rl.md)
TINY = [
    "n_steps=64",
    "batch_size=64",
    "n_epochs=2",
    "eval_freq=128",
    "n_eval_episodes=1",
    "eval_max_episode_steps=60",
    "checkpoint_freq=128",
]


def run_cli(*argv: str) -> int:
    return main([str(a) for a in argv])


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def pm_run(tmp_path_factory) -> Path:
    """A PPO trained for 256 steps on the point-mass env (2 SubprocVecEnv workers)."""
    out = tmp_path_factory.mktemp("ppo-pm")
    rc = run_cli(
        "train",
        "--algo",
        "ppo",
        "--env",
        POINT,
        "--steps",
        256,
        "--seed",
        0,
        "--out",
        out,
        "--n-envs",
        2,
        "--quiet",
        "--hyperparams",
        *TINY,
    )
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def robot_run(tmp_path_factory) -> Path:
    """A PPO trained for 128 steps on the robot env (one DummyVecEnv env)."""
    out = tmp_path_factory.mktemp("ppo-robot")
    rc = run_cli(
        "train",
        "--env",
        ROBOT,
        "--steps",
        128,
        "--out",
        out,
        "--n-envs",
        1,
        "--quiet",
        "--hyperparams",
        *TINY,
    )
    assert rc == 0
    return out


# ----------------------------------------------------------------------------- configs


def test_packaged_configs_load_for_every_algo_env_and_mode():
    from stable_baselines3 import PPO, SAC

    for algo in ALGOS:
        for env_id in ENV_IDS:
            for mode in ("virtual", "residual"):
                cfg = load_config(algo, env_id, mode)
                assert cfg.run["n_timesteps"] > 0 and cfg.run["n_envs"] >= 1
    pm = load_config("ppo", POINT, "residual")
    assert pm.hyperparams["policy_kwargs"]["log_std_init"] == -2.0  # the mode override
    assert load_config("ppo", POINT, "virtual").hyperparams["policy_kwargs"]["log_std_init"] == -1
    # every key the schema accepts is a real constructor argument of the SB3 class
    for algo, cls in (("ppo", PPO), ("sac", SAC)):
        params = set(inspect.signature(cls.__init__).parameters)
        assert set(ALGO_KEYS[algo]) <= params, set(ALGO_KEYS[algo]) - params


@pytest.mark.parametrize(
    ("yaml_text", "needle"),
    [
        ("n_step: 64", "unknown key(s) ['n_step']"),
        ("n_steps: abc", "n_steps must be an integer >= 2, got 'abc'"),
        ("learning_rate: 3e-4", "PyYAML reads 3e-4 as a string"),
        ("gamma: 1.5", "gamma must be in (0, 1], got 1.5"),
        ("use_sde: 1", "use_sde must be true or false"),
        ("policy_kwargs: {net_arch: 64}", "net_arch must be a non-empty list"),
        ("policy_kwargs: {activation: relu}", "unknown key(s) ['activation']"),
        ("normalize: {norm_obs: yes, clip: 5}", "unknown key(s) ['clip']"),
        ("env_kwargs: {action_mode: residual}", "must not set action_mode"),
        ("n_steps: 32\n  batch_size: 64", "exceeds the rollout size"),
    ],
)
def test_malformed_config_fails_before_training(tmp_path, capsys, yaml_text, needle):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(f"{POINT}:\n  {yaml_text}\n")
    out = tmp_path / "run"
    t0 = time.perf_counter()
    rc = run_cli("train", "--env", POINT, "--out", out, "--config", cfg, "--quiet")
    assert rc == 2
    err = capsys.readouterr().err
    assert needle in err, err
    assert not out.exists()  # nothing built, nothing written
    assert time.perf_counter() - t0 < 5.0


def test_config_file_errors_name_the_problem(tmp_path):
    with pytest.raises(ConfigError, match="config file not found"):
        load_config("ppo", POINT, path=tmp_path / "none.yaml")
    other = tmp_path / "other.yaml"
    other.write_text("SomethingElse-v0:\n  n_envs: 1\n")
    with pytest.raises(ConfigError, match=r"no section for env id 'EnergeticSwarmPointMass-v0'"):
        load_config("ppo", POINT, path=other)
    with pytest.raises(ConfigError, match=r"override: unknown key\(s\) \['n_stepz'\]"):
        load_config("ppo", POINT, overrides={"n_stepz": 3})
    with pytest.raises(ConfigError, match="unknown key.*ent_coef.*for sac|target_kl"):
        load_config("sac", POINT, overrides={"target_kl": 0.1})


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--algo", "dqn"], "unknown algorithm 'dqn'; allowed: ['ppo', 'sac']"),
        (["--env", "CartPole-v1"], "unknown env id 'CartPole-v1'; allowed:"),
        (["--action-mode", "direct"], "unknown action mode 'direct'"),
        (["--hyperparams", "n_steps"], "must look like key=value"),
    ],
)
def test_bad_train_arguments_fail_at_once(tmp_path, capsys, argv, needle):
    out = tmp_path / "run"
    rc = run_cli("train", "--out", out, "--quiet", *argv)
    assert rc == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()


def test_bad_env_kwargs_fail_before_training(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"{POINT}:\n  env_kwargs: {{arena_radius: -1.0}}\n")
    rc = run_cli("train", "--env", POINT, "--out", tmp_path / "r", "--config", cfg, "--quiet")
    assert rc == 2
    assert "arena_radius" in capsys.readouterr().err


def test_agents_import_neither_sb3_nor_torch():
    code = (
        "import sys, argparse\n"
        "import swarm_env.rl, swarm_env.cli.rl, swarm_env.rl.evaluate\n"
        "import swarm_env.rl.grid, swarm_env.rl.sbs, swarm_env.rl.policies\n"
        "p = argparse.ArgumentParser(); swarm_env.cli.rl.register(p.add_subparsers())\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('torch', "
        "'stable_baselines3'))\n"
        "assert not bad, bad[:5]\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


# ----------------------------------------------------------------------------- policies


def test_bad_compare_arguments_fail_at_once(tmp_path, capsys):
    base = ["compare", "--env", POINT, "--episodes", 1, "--out", tmp_path / "c", "--quiet"]
    assert run_cli(*base, "--policies", "expert,nope") == 2
    assert "unknown policy 'nope'; allowed: ['expert', 'zero', 'random']" in capsys.readouterr().err
    assert run_cli(*base, "--policies", f"expert,{tmp_path / 'missing.zip'}") == 2
    assert "model file not found" in capsys.readouterr().err
    assert run_cli(*base, "--policies", "zero@direct") == 2
    assert "unknown action mode 'direct'" in capsys.readouterr().err
    assert run_cli(*base[:2], "Nope-v0", *base[3:], "--policies", "expert") == 2
    assert "unknown env id 'Nope-v0'" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_policy_labels_and_modes():
    from swarm_env.rl.policies import parse_policies

    specs = parse_policies("expert,zero,random,zero@residual,expert@virtual")
    assert [(s.label, s.action_mode) for s in specs] == [
        ("expert", "residual"),
        ("zero", "virtual"),
        ("random", "virtual"),
        ("zero@residual", "residual"),
        ("expert@virtual", "virtual"),
    ]
    with pytest.raises(ValueError, match="more than once"):
        parse_policies("zero,zero")


def test_model_action_mode_must_match(pm_run):
    from swarm_env.rl.envs import make_env
    from swarm_env.rl.policies import make_agent, parse_policies

    model = pm_run / "best_model.zip"
    with pytest.raises(ValueError, match="trained with action_mode='virtual'.*'residual'"):
        parse_policies(f"{model}@residual")
    with pytest.raises(ValueError, match="trained with action_mode='virtual'"):
        parse_policies([str(model)], default_mode="residual")
    (spec,) = parse_policies([str(model)])
    assert spec.action_mode == "virtual" and spec.label == str(model)
    agent = make_agent(spec)
    env = make_env(POINT, "residual")
    with pytest.raises(ValueError, match="evaluate it with action_mode='virtual'"):
        agent.start(env, 0)
    env.close()


def test_transfer_space_check_fails_clearly(pm_run):
    from swarm_env.rl.envs import check_compatible, env_signature, make_env
    from swarm_env.rl.policies import read_model_meta

    meta = read_model_meta(pm_run / "model.zip")
    robot = make_env(ROBOT, "virtual")
    check_compatible(meta["signature"], robot)  # the default circle task transfers
    assert env_signature(robot)["observation_names"] == meta["signature"]["observation_names"]
    robot.close()
    big = make_env(POINT, "virtual", env_kwargs={"num_members": 8})
    with pytest.raises(ValueError, match=r"observation shape \(49,\).*\(57,\).*8 members"):
        check_compatible(meta["signature"], big, what="model")
    big.close()
    reg = make_env(POINT, "virtual", env_kwargs={"task": "regulation", "num_members": 6})
    with pytest.raises(ValueError, match="action_scale"):
        check_compatible(meta["signature"], reg, what="model")
    reg.close()


# ----------------------------------------------------------------------------- train + compare


def test_train_outputs(pm_run):
    summary = json.loads((pm_run / "train.json").read_text())
    for name in ("model.zip", "vecnormalize.pkl", "best_model.zip", "best_vecnormalize.pkl"):
        assert (pm_run / name).is_file(), name
    assert list((pm_run / "tb").rglob("events.out.tfevents.*"))
    assert list((pm_run / "checkpoints").glob("model_*_steps.zip"))
    assert list((pm_run / "checkpoints").glob("model_vecnormalize_*_steps.pkl"))
    assert summary["algo"] == "ppo" and summary["action_mode"] == "virtual"
    assert summary["n_envs"] == 2 and summary["vec_env"] == "BatchedVecEnv"
    assert summary["num_timesteps"] >= 256 and summary["wall_time_s"] > 0
    assert summary["config"]["hyperparams"]["n_steps"] == 64
    assert summary["config"]["run"]["training_wrapper"]["alive_bonus"] == 5.0
    hist = summary["training_history"]
    assert hist["timesteps"] and len(hist["ep_len_mean"]) == len(hist["timesteps"])
    assert summary["normalize"]["norm_obs"] is True
    assert summary["env_signature"]["observation_shape"] == [49]


def test_compare_pairs_episodes_and_tables_come_from_rollouts(pm_run, tmp_path):
    out = tmp_path / "cmp"
    model = pm_run / "best_model.zip"
    rc = run_cli(
        "compare",
        "--env",
        POINT,
        "--policies",
        f"expert,zero,random,{model}",
        "--episodes",
        2,
        "--seed",
        5,
        "--steps",
        90,
        "--out",
        out,
        "--quiet",
    )
    assert rc == 0
    for name in ("comparison.md", "comparison.csv", "episodes.csv", "errors.png", "rollouts.npz"):
        assert (out / name).is_file(), name
    # paired: every policy's episode k has the same first observation, times and disturbance
    data = np.load(out / "rollouts.npz")
    labels = list(data["policies"])
    assert labels == ["expert", "zero", "random", str(pm_run / "best_model.zip")]
    for k in range(2):
        obs0 = data[f"p0_e{k}_obs0"]
        t = data[f"p0_e{k}_t"]
        d = data[f"p0_e{k}_disturbance"]
        assert len(t) == 90 and d.shape == (90, 6, 2)
        assert np.allclose(d[:, 0, 0], 2.0 * np.sin(t), atol=1e-6)  # 2 sin t N along x
        for i in range(1, 4):
            n = len(data[f"p{i}_e{k}_t"])
            assert np.array_equal(data[f"p{i}_e{k}_obs0"], obs0)
            assert np.array_equal(data[f"p{i}_e{k}_t"], t[:n])
            assert np.array_equal(data[f"p{i}_e{k}_disturbance"], d[:n])
    assert not np.array_equal(data["p0_e0_obs0"], data["p0_e1_obs0"])  # seeds 5 and 6 differ
    # the env resets with seed + k: episode 1 starts where reset(seed=6) starts
    from swarm_env.rl.envs import make_env

    env = make_env(POINT, "virtual")
    assert np.array_equal(env.reset(seed=6)[0], data["p1_e1_obs0"])
    env.close()
    # the table's numbers are the mean and Student-t CI of the per-episode rows
    episodes = read_csv(out / "episodes.csv")
    table = {r["policy"]: r for r in read_csv(out / "comparison.csv")}
    assert set(table) == set(labels)
    from scipy import stats

    for policy in labels:
        for key in ("return", "center_rmse", "effort"):
            vals = [float(r[key]) for r in episodes if r["policy"] == policy]
            assert len(vals) == 2
            assert float(table[policy][key]) == pytest.approx(np.mean(vals), rel=1e-12)
            ci = stats.t.ppf(0.975, 1) * np.std(vals, ddof=1) / math.sqrt(2)
            assert float(table[policy][f"{key}_ci95"]) == pytest.approx(ci, rel=1e-9, abs=1e-12)
    # ... and the per-episode rows are computed from the recorded series
    ret = float(
        next(r for r in episodes if r["policy"] == "zero" and r["episode"] == "1")["return"]
    )
    assert ret == pytest.approx(float(np.sum(data["p1_e1_reward"])), rel=1e-12)
    ce = data["p0_e0_center_error"]
    t = data["p0_e0_t"]
    rmse = math.sqrt(float(np.mean(ce[t >= t[-1] / 2] ** 2)))
    row = next(r for r in episodes if r["policy"] == "expert" and r["episode"] == "0")
    assert float(row["center_rmse"]) == pytest.approx(rmse, rel=1e-12)
    md = (out / "comparison.md").read_text()
    assert "Student-t" in md and f"| {pm_run / 'best_model.zip'} | virtual |" in md
    assert "Paired difference to the expert" in md


def test_random_policy_has_its_own_rng():
    from swarm_env.rl.envs import make_env
    from swarm_env.rl.evaluate import run_episode
    from swarm_env.rl.policies import make_agent, parse_policies

    (spec,) = parse_policies("random")
    env = make_env(POINT, "virtual", max_episode_steps=20)
    a = run_episode(env, make_agent(spec), 3)
    b = run_episode(env, make_agent(spec), 3)
    c = run_episode(env, make_agent(spec), 4)
    env.close()
    assert np.array_equal(a.reward, b.reward)  # seeded: reproducible
    assert not np.array_equal(a.reward, c.reward)
    env_rng = np.random.default_rng(3)  # the env's own stream for seed 3
    agent = make_agent(spec)
    agent.start(env, 3)
    assert not np.allclose(agent.act(None), env_rng.uniform(-1, 1, 4).astype(np.float32))


@pytest.mark.slow
def test_robot_smoke_train_and_transfer_table(pm_run, robot_run, tmp_path):
    summary = json.loads((robot_run / "train.json").read_text())
    assert summary["env_id"] == ROBOT and summary["vec_env"] == "DummyVecEnv"
    out = tmp_path / "cmp"
    rc = run_cli(
        "compare",
        "--env",
        ROBOT,
        "--policies",
        f"expert,{robot_run / 'model.zip'},{pm_run / 'best_model.zip'}",
        "--episodes",
        2,
        "--seed",
        0,
        "--steps",
        40,
        "--out",
        out,
        "--quiet",
    )
    assert rc == 0
    rows = read_csv(out / "comparison.csv")
    assert [r["policy"] for r in rows] == [
        "expert",
        str(robot_run / "model.zip"),
        str(pm_run / "best_model.zip"),
    ]
    transfer = read_csv(out / "transfer.csv")
    roles = [(r["policy"], r["role"], r["env_id"]) for r in transfer]
    pm_label = str(pm_run / "best_model.zip")
    assert ("expert", "source", POINT) in roles and ("expert", "target", ROBOT) in roles
    assert (pm_label, "source", POINT) in roles and (pm_label, "target", ROBOT) in roles
    assert len(roles) == 4  # the robot-trained model is not a transfer
    here = next(r for r in transfer if r["policy"] == pm_label and r["role"] == "target")
    table = next(r for r in rows if r["policy"] == pm_label)
    assert here["return"] == table["return"]
    md = (out / "comparison.md").read_text()
    assert "## Transfer" in md and f"| {pm_label} | {POINT} → {ROBOT} |" in md


@pytest.mark.slow
def test_expert_row_matches_run_wmr_circle(tmp_path):
    from swarm_env.rl.evaluate import compare
    from swarm_env.scenarios.wmr_circle import WmrConfig
    from swarm_env.studies.wmr_circle import run_wmr_circle

    res = compare(ROBOT, "expert", tmp_path, episodes=1, seed=2, steps=300, plot=False)
    mine = res.records["expert"][0].metrics
    run = run_wmr_circle(WmrConfig(seed=2, duration=5.0), None, video=None)
    ref = dict(run.metrics)
    # The env observes the swarm model the controller acts on (between re-initialisations
    # it runs ahead of the robots); the run's model-side series are the same quantities.
    t, err = run.series["t"], run.series["center_error"]
    err = np.linalg.norm(err, axis=1) if err.ndim > 1 else err
    ref["model_center_rmse_steady"] = float(np.sqrt(np.mean(err[t >= t[-1] / 2] ** 2)))
    for key, theirs in (
        ("center_rmse", "model_center_rmse_steady"),
        ("temperature_error", "model_temperature_steady_error"),
        ("potential_error", "model_potential_steady_error"),
        ("infeasible_steps", "allocation_infeasible_steps"),
        ("collisions", "robot_collisions"),
        ("steps", "steps"),
    ):
        assert mine[key] == pytest.approx(ref[theirs], rel=1e-9, abs=1e-12), key
    row = res.rows[0]
    assert row["center_rmse"] == pytest.approx(ref["model_center_rmse_steady"], rel=1e-9)


# ----------------------------------------------------------------------------- grid


def _grid_config(tmp_path: Path) -> Path:
    """A section valid for PPO and SAC; the residual runs get an env keyword the env rejects."""
    cfg = tmp_path / "grid.yaml"
    cfg.write_text(
        f"{POINT}:\n"
        "  eval_freq: 64\n  n_eval_episodes: 1\n  eval_max_episode_steps: 30\n"
        "  max_episode_steps: 100\n  batch_size: 64\n  checkpoint_freq: 1000\n"
        "  policy_kwargs: {net_arch: [16]}\n"
        "  action_mode_overrides:\n    residual: {env_kwargs: {arena_radius: -1.0}}\n"
    )
    return cfg


def test_grid_runs_jobs_reports_failure_and_resumes(tmp_path, capsys):
    cfg = _grid_config(tmp_path)
    out = tmp_path / "grid"
    argv = [
        "grid",
        "--algos",
        "ppo",
        "--seeds",
        "0",
        "--action-modes",
        "virtual,residual",
        "--env",
        POINT,
        "--steps",
        128,
        "--out",
        out,
        "--workers",
        2,
        "--config",
        cfg,
        "--hyperparams",
        "n_steps=64",
        "--quiet",
    ]
    assert run_cli(*argv) == 1  # the residual run failed
    printed = capsys.readouterr().out
    assert "FAILED ppo-residual-s0" in printed and "arena_radius" in printed
    assert (out / "results" / "ppo-virtual-s0.json").is_file()
    assert (out / "failed" / "ppo-residual-s0.json").is_file()
    assert (out / "runs" / "ppo-virtual-s0" / "model.zip").is_file()
    assert "| ppo-virtual-s0 | done |" in (out / "grid.md").read_text()
    stamp = (out / "runs" / "ppo-virtual-s0" / "model.zip").stat().st_mtime_ns
    assert run_cli(*argv) == 1  # again: the finished run is skipped, the failed one retried
    assert "skipped 1, failed 1" in capsys.readouterr().out
    assert (out / "runs" / "ppo-virtual-s0" / "model.zip").stat().st_mtime_ns == stamp
    assert "| ppo-virtual-s0 | skipped (done before) |" in (out / "grid.md").read_text()


def test_grid_checks_every_config_first(tmp_path, capsys):
    out = tmp_path / "g"
    assert run_cli("grid", "--algos", "ppo,dqn", "--out", out, "--quiet") == 2
    assert "unknown algorithm 'dqn'" in capsys.readouterr().err
    assert run_cli("grid", "--action-modes", "virtual,raw", "--out", out, "--quiet") == 2
    assert "unknown action mode 'raw'" in capsys.readouterr().err
    assert run_cli("grid", "--address", "127.0.0.1:6379", "--out", out, "--quiet") == 2
    assert not out.exists()


@pytest.mark.slow
def test_grid_on_local_ray(tmp_path):
    try:
        import ray  # noqa: F401
    except ImportError:
        pytest.skip("ray is not installed (pip install 'swarm_env[ray]')")
    from swarm_env.rl.grid import run_grid

    res = run_grid(
        ["ppo", "sac"],
        [0],
        ["virtual"],
        POINT,
        tmp_path,
        steps=128,
        config=_grid_config(tmp_path),
        workers=2,
        ray=True,
        progress=False,
    )
    assert sorted(res.report.done) == ["ppo-virtual-s0", "sac-virtual-s0"], res.report.errors
    for key in res.report.done:
        assert (tmp_path / "runs" / key / "model.zip").is_file()
        assert (
            json.loads((tmp_path / "runs" / key / "train.json").read_text())["machine"][
                "torch_threads"
            ]
            == 1
        )


# ----------------------------------------------------------------------------- video


def test_side_by_side_video(pm_run, tmp_path, capsys):
    import imageio.v3 as iio

    out = tmp_path / "sbs.mp4"
    rc = run_cli(
        "sbs-video",
        "--env",
        POINT,
        "--policy",
        pm_run / "best_model.zip",
        "--seed",
        1,
        "--out",
        out,
        "--steps",
        30,
        "--fps",
        20,
    )
    assert rc == 0
    assert "same first observation: True" in capsys.readouterr().out
    frames = iio.imread(out)
    assert frames.shape[0] == 11  # t = 0, 3, ..., 30 steps (the last after both ended)
    assert frames.shape[2] == 2 * 320 + 4 and frames.shape[1] == 320 + 22
    bar = frames[0, :22].astype(int)
    assert (bar[:, :320].max(axis=-1) > 200).any() and (bar[:, 324:].max(axis=-1) > 200).any()


# ----------------------------------------------------------------------------- learning


def _learn(out: Path, mode: str, steps: int) -> dict:
    rc = run_cli(
        "train", "--env", POINT, "--steps", steps, "--seed", 0, "--out", out,
        "--action-mode", mode, "--n-envs", 1, "--torch-threads", 1, "--quiet",
        "--hyperparams", "max_episode_steps=120", "eval_freq=5000", "n_eval_episodes=2",
        "checkpoint_freq=1000000", "n_steps=512", "batch_size=64",
    )  # fmt: skip
    assert rc == 0
    return json.loads((out / "train.json").read_text())


@pytest.mark.slow
def test_cloned_and_fine_tuned_virtual_policy_tracks_where_untrained_ones_fail(tmp_path):
    """Virtual mode, where a policy must learn: behaviour cloning (3 DAgger rounds) then
    8k PPO steps on the batched env give a policy whose center RMSE is below a tenth of
    zero's and random's in every one of 4 paired 5 s episodes, without termination; the
    same network untrained (the curve's first point, before cloning) loses the swarm."""
    from swarm_env.rl.evaluate import compare

    config = tmp_path / "bc.yml"
    config.write_text(
        f"{POINT}:\n"
        "  n_envs: 16\n  vec_env: batched\n  normalize: false\n"
        "  max_episode_steps: 300\n  eval_freq: 100000\n  n_eval_episodes: 2\n"
        "  eval_max_episode_steps: 300\n  checkpoint_freq: 1000000\n"
        "  pretrain: {rounds: 3, n_envs: 32, steps: 300, epochs: 5, critic_steps: 2048,\n"
        "             action_weights: [1.0, 1.0, 10.0, 100.0]}\n"
        "  n_steps: 128\n  batch_size: 512\n  n_epochs: 3\n  learning_rate: 1.0e-5\n"
        "  policy_kwargs: {net_arch: {pi: [128, 128], vf: [64, 64]}, log_std_init: -3.0}\n"
    )
    untrained = tmp_path / "untrained"
    for out, extra in ((untrained, ["pretrain=null"]), (tmp_path / "ppo", [])):
        rc = run_cli(
            "train", "--env", POINT, "--steps", 8192 if extra == [] else 1, "--seed", 0,
            "--out", out, "--config", config, "--torch-threads", 1, "--quiet",
            *(["--hyperparams", *extra] if extra else []),
        )  # fmt: skip
        assert rc == 0
    res = compare(
        POINT,
        f"zero,random,{untrained / 'model.zip'},{tmp_path / 'ppo' / 'best_model.zip'}",
        tmp_path / "cmp", episodes=4, seed=50, steps=300, plot=False, transfer=False,
    )  # fmt: skip
    zero, rand, before, after = (res.records[k] for k in res.records)
    for k in range(4):
        worst = min(zero[k].metrics["center_rmse"], rand[k].metrics["center_rmse"])
        assert after[k].metrics["center_rmse"] < 0.1 * worst, (k, after[k].metrics, worst)
        assert not after[k].metrics["terminated"]
        assert before[k].metrics["center_rmse"] > 0.5 * worst  # untrained: no better


def test_layer_fit_learns_the_labels_inside_the_layers():
    """fit_layer_path: least squares on expert-labelled observations makes a SkipMlpPolicy
    linear in the observation (the MLP's head columns zero) and equal to the labels at
    every sample inside the boundary layers, and on fresh observations too."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from swarm_env.envs.expert import ExpertPolicy
    from swarm_env.envs.vector import PointMassVectorEnv
    from swarm_env.rl.imitation import fit_layer_path, policy_actions
    from swarm_env.rl.networks import SkipMlpPolicy
    from swarm_env.rl.vec_env import BatchedVecEnv

    torch.set_num_threads(1)
    model = PPO(
        SkipMlpPolicy,
        VecMonitor(BatchedVecEnv(2, {"action_mode": "virtual"})),
        policy_kwargs={"net_arch": {"pi": [16], "vf": [16]}},
        device="cpu",
        seed=0,
    )
    env = PointMassVectorEnv(8, action_mode="virtual")
    expert = ExpertPolicy(env)
    sliding = env.expert_spec.layout.sliding

    def rollout(seed: int) -> tuple[np.ndarray, np.ndarray]:
        obs, _ = env.reset(seed=seed)
        data = []
        for _ in range(200):
            label, _ = expert.predict(obs)
            data.append((obs, label))
            obs, *_ = env.step(label)
        return np.concatenate([o for o, _ in data]), np.concatenate([a for _, a in data])

    obs, label = rollout(0)
    rms = fit_layer_path(model.policy, obs, label, sliding)
    assert max(rms) < 1e-6, rms
    n_obs = obs.shape[1]
    assert not model.policy.action_net.weight[:, :-n_obs].abs().any()
    fresh, fresh_label = rollout(1)
    inside = (np.abs(fresh[:, sliding]) < 1.0) & (np.abs(fresh_label) < 1.0)
    err = np.abs(policy_actions(model.policy, fresh) - fresh_label)
    assert inside.mean() > 0.5 and err[inside].max() < 1e-4, err[inside].max()


def test_layer_fit_of_some_entries_leaves_the_others_to_adam():
    """clone_expert with layer_entries: those rows of the head read only the observation,
    the others keep the MLP (trained by Adam)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from swarm_env.rl.imitation import CloneConfig, clone_expert
    from swarm_env.rl.networks import SkipMlpPolicy
    from swarm_env.rl.vec_env import BatchedVecEnv

    torch.set_num_threads(1)
    venv = VecMonitor(BatchedVecEnv(2, {"action_mode": "virtual"}))
    model = PPO(
        SkipMlpPolicy, venv, policy_kwargs={"net_arch": {"pi": [16], "vf": [16]}},
        device="cpu", seed=0,
    )  # fmt: skip
    cfg = CloneConfig(rounds=2, n_envs=8, steps=40, epochs=1, layer_fit=True,
                      layer_entries=[2, 3])  # fmt: skip
    history = clone_expert(model, {"action_mode": "virtual"}, cfg, seed=0)
    assert len(history) == 2 and all(np.isfinite(h["loss"]) for h in history)
    mlp_columns = model.policy.action_net.weight[:, :16]
    assert not mlp_columns[2:].abs().any() and mlp_columns[:2].abs().all()


@pytest.mark.slow
def test_ppo_virtual_learns_on_its_training_episodes(tmp_path):
    """PPO from scratch (virtual mode, 40k steps): training episodes get longer and better.

    At this budget the deterministic policy does not yet beat ``zero`` reliably on
    evaluation (docs/rl.md: not even at 200k steps on 30 s episodes); what holds for
    every seed tried is the learning signal itself, averaged over SB3's last 100
    training episodes (shaped reward, 2 s episodes).
    """
    summary = _learn(tmp_path / "ppo", "virtual", 40_000)
    hist = summary["training_history"]
    assert len(hist["timesteps"]) >= 30
    first_len, last_len = np.mean(hist["ep_len_mean"][:3]), np.mean(hist["ep_len_mean"][-3:])
    first_rew, last_rew = np.mean(hist["ep_rew_mean"][:3]), np.mean(hist["ep_rew_mean"][-3:])
    assert last_len > first_len + 8, hist["ep_len_mean"]
    assert last_rew > first_rew + 50, hist["ep_rew_mean"]


# ----------------------------------------------------------------------------- layout


def test_rl_and_env_modules_stay_small():
    """No module of swarm_env.rl or swarm_env.envs passes 600 lines (a larger one is two)."""
    sizes = {
        str(p.relative_to(ROOT)): len(p.read_text().splitlines())
        for folder in ("swarm_env/rl", "swarm_env/envs")
        for p in (ROOT / folder).glob("*.py")
    }
    big = {k: v for k, v in sizes.items() if v > 600}
    assert not big, big


# ----------------------------------------------------------------------------- rl-zoo3


@pytest.mark.slow
def test_rl_zoo3_trains_with_our_yaml(tmp_path):
    """``python -m rl_zoo3.train ... -conf agents/rl-zoo3-ppo.yml`` with a 2048-step
    override: the zoo reads our section (hyperparameters and training wrapper), trains
    one PPO iteration and saves a model that acts in the env."""
    pytest.importorskip("rl_zoo3")
    import yaml
    from stable_baselines3 import PPO

    cmd = [
        sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", POINT,
        "--gym-packages", "swarm_env", "-conf", str(ROOT / "agents" / "rl-zoo3-ppo.yml"),
        "-n", "2048", "--eval-freq", "-1", "-f", str(tmp_path), "--seed", "3",
    ]  # fmt: skip
    subprocess.run(cmd, check=True, cwd=tmp_path, capture_output=True)
    run = tmp_path / "ppo" / f"{POINT}_1"
    model = PPO.load(run / f"{POINT}.zip", device="cpu")
    assert model.num_timesteps == 2048 and model.n_steps == 1024
    assert model.observation_space.shape == (49,)
    config = dict(yaml.unsafe_load((run / POINT / "config.yml").read_text()))  # zoo: OrderedDict
    assert "swarm_env.rl.envs.TrainingWrapper" in str(config["env_wrapper"])
    from swarm_env.rl.envs import make_env

    env = make_env(POINT, "virtual")
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action)
    env.close()


def test_train_without_the_rl_extra_says_which_extra(monkeypatch, tmp_path, capsys):
    """Without stable-baselines3 installed, `train` exits 2 naming the 'rl' extra (no
    traceback)."""
    import sys

    from swarm_env.cli import main

    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # as if not installed
    code = main(["train", "--algo", "ppo", "--env", "EnergeticSwarmPointMass-v0",
                 "--steps", "64", "--out", str(tmp_path / "t")])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err
    assert "stable_baselines3" in err and "swarm_env[rl]" in err
