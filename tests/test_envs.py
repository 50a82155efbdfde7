"""The Gymnasium environments: API checkers, determinism, expert quality, vector envs, lifetime."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env, data_equivalence

import swarm_env
from swarm_env import CoincidentMembersError, ExpertPolicy
from swarm_env.scenarios.wmr_circle import WmrConfig

ROOT = Path(__file__).resolve().parents[1]
ROBOT = "EnergeticSwarm-v0"
POINT = "EnergeticSwarmPointMass-v0"
ENV_IDS = [ROBOT, POINT]
INFO_KEYS = set(
    "t temperature potential center_error min_distance bound nu allocation_status feasible "
    "allocation_residual min_feasible_bound max_abs_u u_effort saturated infeasible "
    "collision escaped termination reward_terms".split()
)


def make(env_id: str, **kwargs):
    return gymnasium.make(env_id, **kwargs)


def rollout(env, actions, seed):
    """Observations, rewards and infos of ``actions`` from ``reset(seed=seed)``."""
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, info)]
    for a in actions:
        obs, r, terminated, truncated, info = env.step(a)
        out.append((obs, r, info))
        assert not (terminated or truncated)
    return out


def same(a, b) -> bool:
    return data_equivalence(a, b, exact=True)


def run_policy(env_id: str, policy: str, steps: int, seed: int = 0, **kwargs) -> float:
    env = make(env_id, **kwargs)
    try:
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        expert = ExpertPolicy(env)
        total = 0.0
        for _ in range(steps):
            if policy == "expert":
                action, _ = expert.predict(obs)
            elif policy == "zero":
                action = np.zeros(env.action_space.shape, dtype=np.float32)
            else:
                action = env.action_space.sample()
            obs, reward, terminated, truncated, _ = env.step(action)
            total += reward
            if terminated or truncated:
                break
        return total
    finally:
        env.close()


# ----------------------------------------------------------------------------- registration


def test_make_by_module_prefix_without_importing_swarm_env_and_no_engine_for_point_mass():
    code = (
        "import sys, gymnasium\n"
        "assert 'swarm_env' not in sys.modules\n"
        f"env = gymnasium.make('swarm_env:{POINT}', render_mode='rgb_array')\n"
        "env.reset(seed=0); env.step(env.action_space.sample()); env.render()\n"
        "assert env.spec.max_episode_steps == 1800, env.spec\n"
        "assert isinstance(env.spec.entry_point, str)\n"
        "bad = sorted(m for m in sys.modules if m.startswith('pybullet'))\n"
        "assert not bad, bad  # the point-mass env never loads the physics engine\n"
        f"env = gymnasium.make('swarm_env:{ROBOT}')\n"
        "assert env.spec.max_episode_steps == 1800\n"
        "env.close()\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_registered_after_import():
    for env_id in ENV_IDS:
        spec = gymnasium.spec(env_id)
        assert spec.max_episode_steps == 1800
        assert isinstance(spec.entry_point, str)
    swarm_env.envs.register_envs()  # idempotent, no re-registration warning
    env = gymnasium.make(POINT)
    assert env.metadata["render_fps"] == 60
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_and_sb3_checkers_pass_without_warnings(env_id):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make(env_id, render_mode="rgb_array")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            # the robot env declares "human" (PyBullet's GUI): without a display the
            # checker cannot make it; rgb_array rendering is tested below
            headless = "human" in env.metadata["render_modes"] and not os.environ.get("DISPLAY")
            check_env(env.unwrapped, skip_render_check=headless)
            sb3_check_env(env.unwrapped)
        messages = [str(w.message) for w in caught]
        assert not messages, messages
    finally:
        env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_spaces_observations_and_reward_terms(env_id):
    env = make(env_id)
    try:
        base = env.unwrapped
        n, m = base.dim, base.num_members
        assert env.action_space.shape == (n + 2,) and env.action_space.dtype == np.float32
        assert env.observation_space.shape == (5 * n + 15 + 2 * m * n,)
        assert len(base.observation_names) == env.observation_space.shape[0]
        obs, info = env.reset(seed=1)
        assert obs in env.observation_space
        env.action_space.seed(1)
        for _ in range(40):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample() * 3)
            assert obs.dtype == np.float32 and obs in env.observation_space
            assert np.all(np.isfinite(obs)) and math.isfinite(reward)
            assert reward == sum(info["reward_terms"].values())  # exactly
            assert all(v <= 0.0 for v in info["reward_terms"].values())
            assert INFO_KEYS <= set(info), INFO_KEYS - set(info)
            assert info["min_feasible_bound"] is None  # the LP only on request
            if terminated:
                break
        if env_id == ROBOT:
            assert info["robot_tracking_error"] >= 0.0
    finally:
        env.close()


def test_min_feasible_bound_on_request():
    env = make(POINT, compute_min_bound=True)
    env.reset(seed=0)
    for _ in range(5):
        _, _, _, _, info = env.step(np.zeros(4, dtype=np.float32))
        assert info["feasible"]
        assert 0.0 <= info["min_feasible_bound"] <= info["bound"] + 1e-9
        assert info["min_feasible_bound"] <= info["max_abs_u"] + 1e-6
    env.close()


# ----------------------------------------------------------------------------- determinism


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_same_actions_identical_different_seeds_differ(env_id):
    rng = np.random.default_rng(7)
    actions = rng.uniform(-1, 1, size=(200, 4)).astype(np.float32)
    # residual mode keeps the swarm together under random actions for 200 steps
    env_a, env_b = make(env_id, action_mode="residual"), make(env_id, action_mode="residual")
    try:
        a = rollout(env_a, actions, seed=3)
        b = rollout(env_b, actions, seed=3)
        assert same(a, b)
        c = rollout(env_b, actions[:5], seed=4)
        assert not np.array_equal(a[0][0], c[0][0])
    finally:
        env_a.close()
        env_b.close()


def test_robot_env_reused_matches_fresh_and_alternating_envs_match_alone():
    actions = np.random.default_rng(0).uniform(-1, 1, size=(200, 4)).astype(np.float32)
    fresh = make(ROBOT, action_mode="residual")
    reused = make(ROBOT, action_mode="residual")
    try:
        alone = rollout(fresh, actions, seed=0)
        rollout(reused, actions[::-1], seed=5)  # dirty the solver state first
        again = rollout(reused, actions, seed=0)
        assert same(alone, again)
        # two envs stepped alternately in one process
        e1, e2 = fresh, reused
        o1, _ = e1.reset(seed=0)
        o2, _ = e2.reset(seed=1)
        third = make(ROBOT, action_mode="residual")
        alone_1 = rollout(third, actions[:100], seed=1)
        third.close()
        for k, a in enumerate(actions[:100]):
            o1, r1, _, _, i1 = e1.step(a)
            o2, r2, _, _, i2 = e2.step(a)
            assert np.array_equal(o1, alone[k + 1][0]) and r1 == alone[k + 1][1]
            assert np.array_equal(o2, alone_1[k + 1][0]) and r2 == alone_1[k + 1][1]
    finally:
        fresh.close()
        reused.close()


# ----------------------------------------------------------------------------- expert


@pytest.fixture(scope="module")
def wmr_series():
    from swarm_env.scenarios.wmr_circle import WmrConfig
    from swarm_env.studies.wmr_circle import run_wmr_circle

    return run_wmr_circle(WmrConfig(seed=2, duration=5), None, video=None).series


def expert_episode(action_mode: str, steps: int, seed: int):
    env = make(ROBOT, action_mode=action_mode)
    expert = ExpertPolicy(env)
    obs, info = env.reset(seed=seed)
    rows = [info]
    try:
        for _ in range(steps):
            action, _ = expert.predict(obs)
            obs, _, terminated, _, info = env.step(action)
            rows.append(info)
            assert not terminated
    finally:
        env.close()
    return {k: np.array([r[k] for r in rows]) for k in ("temperature", "potential", "center_error")}


def test_reset_draws_the_wmr_circle_initial_state():
    from swarm_env.scenarios.wmr_circle import WmrConfig

    env = make(POINT)
    for seed in (0, 5):
        env.reset(seed=seed)
        x, v = WmrConfig(seed=seed).initial_state(np.random.default_rng(seed))
        assert np.array_equal(env.unwrapped._x, x) and np.array_equal(env.unwrapped._v, v)
    env.close()


def test_expert_residual_mode_reproduces_wmr_circle_tick_for_tick(wmr_series):
    # info after step k is the state tick k + 1 of the run starts from
    got = expert_episode("residual", 299, seed=2)
    for key in ("temperature", "potential", "center_error"):
        np.testing.assert_allclose(got[key], wmr_series[key][:300], rtol=0, atol=1e-12)


def test_expert_virtual_mode_matches_wmr_circle_within_noise(wmr_series):
    got = expert_episode("virtual", 299, seed=2)
    steady = slice(120, 300)  # after 2 s
    s = wmr_series
    assert np.max(np.abs(got["temperature"][steady] - s["temperature"][steady])) < 0.05
    assert np.max(np.abs(got["potential"][steady] - s["potential"][steady])) < 0.5
    assert np.max(np.abs(got["center_error"][steady] - s["center_error"][steady])) < 0.01
    # same quality: steady errors of the same size as the run's
    for key, target in (("temperature", 1.0), ("potential", 30.0)):
        err_env = np.max(np.abs(got[key][steady] - target))
        err_run = np.max(np.abs(s[key][steady] - target))
        assert err_env <= 1.1 * err_run + 0.01, (key, err_env, err_run)


@pytest.mark.slow
@pytest.mark.parametrize(("env_id", "steps"), [(POINT, 600), (ROBOT, 300)])
def test_expert_costs_a_tenth_of_zero_and_random(env_id, steps):
    """Costs (minus the returns; every reward term is a penalty): the expert's is below a
    tenth of the zero and random policies' (which lose the swarm and pay the termination)."""
    cost = {p: -run_policy(env_id, p, steps) for p in ("expert", "zero", "random")}
    assert min(cost.values()) >= 0.0, cost
    assert 10.0 * cost["expert"] < min(cost["zero"], cost["random"]), cost
    assert cost["expert"] < 100.0, cost


def test_point_mass_regulation_task_and_other_sizes():
    env = make(POINT, task="regulation")
    base = env.unwrapped
    assert base.num_members == 20 and base.task.bounds is None
    expert = ExpertPolicy(env)
    obs, _ = env.reset(seed=0)
    for _ in range(900):
        obs, _, terminated, _, info = env.step(expert.predict(obs)[0])
        assert not terminated
    assert abs(info["temperature"] - 1.0) < 0.05 and abs(info["potential"] - 200.0) < 2.0
    assert info["center_error"] < 0.05 and info["bound"] == math.inf
    env.close()
    for kwargs in ({"dim": 3}, {"num_members": 10}, {"task": "regulation", "dim": 1}):
        env = make(POINT, action_mode="residual", **kwargs)
        obs, _ = env.reset(seed=0)
        for _ in range(60):
            obs, _, terminated, _, _ = env.step(np.zeros(env.action_space.shape))
            assert not terminated and obs in env.observation_space
        env.close()


def test_expert_policy_interface_and_errors():
    env = make(POINT, action_mode="residual")
    expert = ExpertPolicy(env)
    obs, _ = env.reset(seed=0)
    action, state = expert.predict(obs, state="s", episode_start=np.array([True]))
    assert state == "s" and np.array_equal(action, np.zeros(4, dtype=np.float32))
    batch, _ = expert.predict(np.stack([obs, obs, obs]))
    assert batch.shape == (3, 4) and batch.dtype == np.float32
    with pytest.raises(ValueError, match=r"shape \(49,\) or \(batch, 49\)"):
        expert.predict(obs[:-1])
    env.close()
    with pytest.raises(TypeError, match="EnergeticSwarm"):
        ExpertPolicy(gymnasium.make("CartPole-v1"))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_observation_is_sufficient_for_the_expert(env_id):
    """The expert computed from the observation equals the env's own controller.

    Virtual mode, 240 steps from two initial states (one with changed targets): every
    action equals clip(nu / scale) of the privileged controller to float32 rounding, and
    nu itself to 1e-5 (relative or absolute), until the episode ends.
    """
    env = make(env_id, action_mode="virtual")
    expert = ExpertPolicy(env)
    base = env.unwrapped
    try:
        changed = {"temperature_target": 1.5, "potential_target": 25.0}
        for seed, options in ((0, None), (3, changed)):
            obs, _ = env.reset(seed=seed, options=options)
            assert obs[base.layout.targets].tolist() == pytest.approx(
                [1.0, 1.0] if options is None else [1.5, 25.0 / 30.0]
            )
            for _ in range(240):
                nu = base.expert_nu()
                np.testing.assert_allclose(expert.nu(obs), nu, rtol=1e-5, atol=1e-5)
                action, _ = expert.predict(obs)
                ref = np.clip(nu / base.action_scale, -1.0, 1.0)
                np.testing.assert_allclose(action, ref, rtol=0, atol=1e-6)
                obs, _, terminated, _, _ = env.step(action)
                if terminated:  # a close pass of the robots; the agreement held until here
                    break
    finally:
        env.close()


def test_observation_is_not_clipped():
    """A fast member observes its true (large) relative velocity; nothing is clipped at 10."""
    env = make(POINT)
    base = env.unwrapped
    x, v = WmrConfig().initial_state(np.random.default_rng(0))
    v[2] = (30.0, 0.0)
    obs, _ = env.reset(seed=0, options={"x": x, "v": v})
    rel = obs[base.layout.velocities].reshape(6, 2) * base.speed_scale
    np.testing.assert_allclose(rel, v - v.mean(axis=0), rtol=1e-6, atol=1e-5)
    assert np.abs(obs).max() > 15.0  # the layout before this one clipped every entry at 10
    env.close()


@pytest.mark.slow
def test_expert_on_vector_envs_and_sb3_evaluate_policy():
    """Single env, Sync/Async/batched Gymnasium vector envs, DummyVecEnv and SubprocVecEnv
    give the expert the same episodes: equal returns over 120 steps from the same seeds
    (SB3's evaluate_policy on the SB3 ones; virtual mode, where its actions matter)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    kw = {"action_mode": "virtual", "max_episode_steps": 120}
    alone = []
    for seed in (5, 6):
        env = make(POINT, **kw)
        expert = ExpertPolicy(env)
        obs, _ = env.reset(seed=seed)
        total = 0.0
        for _ in range(120):
            obs, r, _, _, _ = env.step(expert.predict(obs)[0])
            total += r
        alone.append(total)
        env.close()
    for mode in ("sync", "async", "vector_entry_point"):
        vec = gymnasium.make_vec(f"swarm_env:{POINT}", num_envs=2, vectorization_mode=mode, **kw)
        expert = ExpertPolicy(vec)
        obs, _ = vec.reset(seed=5)
        total = np.zeros(2)
        for _ in range(120):
            obs, r, _, _, _ = vec.step(expert.predict(obs)[0])
            total += r
        vec.close()
        np.testing.assert_allclose(total, alone, rtol=1e-9, err_msg=mode)
    for cls in (DummyVecEnv, SubprocVecEnv):
        venv = make_vec_env(f"swarm_env:{POINT}", n_envs=2, seed=5, vec_env_cls=cls, env_kwargs={
            "action_mode": "virtual", "max_episode_steps": 120})  # fmt: skip
        returns, lengths = evaluate_policy(
            ExpertPolicy(venv), venv, n_eval_episodes=2, return_episode_rewards=True
        )
        venv.close()
        assert lengths == [120, 120]
        np.testing.assert_allclose(returns, alone, rtol=1e-6)  # SB3 sums float32 rewards


def test_expert_refuses_normalised_observations():
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize(DummyVecEnv([lambda: make(POINT)]))
    with pytest.raises(TypeError, match="VecNormalize"):
        ExpertPolicy(venv)
    assert ExpertPolicy(venv.venv).layout.size == 49
    venv.close()


def test_truncated_after_1800_steps():
    env = make(POINT, action_mode="residual")
    env.reset(seed=0)
    zero = np.zeros(4, dtype=np.float32)
    for k in range(1800):
        _, _, terminated, truncated, _ = env.step(zero)
        assert not terminated
        assert truncated == (k == 1799)
    env.close()


# ----------------------------------------------------------------------------- episode end


def test_collision_escape_and_failures_terminate_finitely():
    env = make(POINT)
    base = env.unwrapped
    x, v = WmrConfig().initial_state(np.random.default_rng(0))
    close = x.copy()
    close[1] = close[0] + (0.3, 0.0)
    env.reset(seed=0, options={"x": close, "v": v})
    _, reward, terminated, _, info = env.step(np.zeros(4))
    assert terminated and info["termination"] == "collision" and info["collision"]
    assert info["reward_terms"]["termination"] == -100.0 and math.isfinite(reward)

    far = x.copy()
    far[2] = (30.0, 0.0)
    env.reset(seed=0, options={"x": far, "v": v})
    _, _, terminated, _, info = env.step(np.zeros(4))
    assert terminated and info["termination"] == "escape" and info["escaped"]

    env.reset(seed=0)

    def coincide():
        raise CoincidentMembersError("members 0 and 1 coincide")

    base._plant_step = coincide
    obs, reward, terminated, _, info = env.step(np.zeros(4))
    assert terminated and info["termination"] == "coincident"
    assert np.all(np.isfinite(obs)) and math.isfinite(reward)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4))
    del base._plant_step

    huge = v.copy()
    huge[0] = (1e200, 0.0)  # T overflows: the model cannot be evaluated
    with pytest.raises(ValueError, match="non-finite"):
        env.reset(seed=0, options={"x": x, "v": huge})
    env.reset(seed=0, options={"x": x, "v": v})
    plant_step = base._plant_step

    def diverge():
        rec = plant_step()
        base._sim.x = np.full_like(x, np.inf)  # the integration blew up in this step
        return rec

    base._plant_step = diverge
    obs, reward, terminated, _, info = env.step(np.zeros(4))
    assert terminated and info["termination"] == "non_finite"
    assert np.all(np.isfinite(obs)) and math.isfinite(reward)
    env.close()


def test_reset_options():
    env = make(POINT)
    x, v = WmrConfig().initial_state(np.random.default_rng(9))
    _, info = env.reset(options={"x": x, "v": v, "temperature_target": 2.0})
    assert np.array_equal(env.unwrapped._x, x)
    _, _, _, _, info = env.step(np.zeros(4))
    t = info["temperature"]
    assert info["reward_terms"]["temperature"] == pytest.approx(-((t - 2.0) ** 2))
    with pytest.raises(TypeError, match=r"valid options are \['potential_target'"):
        env.reset(options={"bogus": 1})
    with pytest.raises(ValueError, match=r"options\['x'\] must have shape \(6, 2\)"):
        env.reset(options={"x": np.zeros((5, 2))})
    with pytest.raises(ValueError, match="potential_target"):
        env.reset(options={"potential_target": -1.0})
    env.close()


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_bad_actions_and_arguments(env_id):
    env = make(env_id)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be finite; got \[nan\] at index \[1\]"):
        env.step(np.array([0.0, np.nan, 0.0, 0.0], dtype=np.float32))
    with pytest.raises(ValueError, match="inf"):
        env.step([np.inf, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        env.step(np.zeros(3))
    # out of range is clipped, not an error
    _, _, _, _, info = env.step(np.array([5.0, -5.0, 0.0, 0.0]))
    assert np.allclose(info["nu"][:2], env.unwrapped.action_scale[:2] * [1.0, -1.0])
    env.close()
    with pytest.raises(TypeError, match=r"unknown make option\(s\) \['bogus'\]; valid options"):
        make(env_id, bogus=1)
    with pytest.raises(ValueError, match="action_mode must be one of"):
        make(env_id, action_mode="x")
    with pytest.raises(ValueError, match="residual_scale"):
        make(env_id, residual_scale=-1.0)
    with pytest.raises(ValueError, match="reward_weights has unknown key"):
        make(env_id, reward_weights={"speed": 1.0})
    cls = gymnasium.spec(env_id).entry_point
    with pytest.raises(ValueError, match="render_mode must be one of"):
        gymnasium.envs.registration.load_env_creator(cls)(render_mode="ansi")


def test_bad_point_mass_arguments():
    with pytest.raises(ValueError, match="num_members must be an integer >= 2, got 1"):
        make(POINT, num_members=1)
    with pytest.raises(ValueError, match="task must be one of"):
        make(POINT, task="spiral")
    with pytest.raises(ValueError, match="dim must be an integer >= 2 for task='circle'"):
        make(POINT, dim=1)
    with pytest.raises(ValueError, match="collision_distance"):
        make(POINT, collision_distance=-0.1)


# ----------------------------------------------------------------------------- render


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_render_and_record_video(env_id, tmp_path):
    pytest.importorskip("moviepy", reason="gymnasium's RecordVideo needs moviepy")
    env = make(env_id, render_mode="rgb_array", width=160, height=128)
    env = gymnasium.wrappers.RecordVideo(
        env, str(tmp_path / "videos"), episode_trigger=lambda ep: True, disable_logger=True
    )
    obs, _ = env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (128, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 0  # not a blank image
    for _ in range(20):
        env.step(ExpertPolicy(env).predict(obs)[0])
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000


# ----------------------------------------------------------------------------- vector envs


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_async_vector_env_and_subproc_vec_env(env_id):
    from stable_baselines3.common.vec_env import SubprocVecEnv

    # the "swarm_env:" prefix registers the envs in fresh worker processes
    full_id = f"swarm_env:{env_id}"
    vec = gymnasium.vector.AsyncVectorEnv(
        [lambda: gymnasium.make(full_id) for _ in range(2)], context="forkserver"
    )
    try:
        obs, _ = vec.reset(seed=[0, 1])
        assert obs.shape == (2, *vec.single_observation_space.shape)
        assert not np.array_equal(obs[0], obs[1])
        for _ in range(3):
            obs, reward, terminated, truncated, info = vec.step(vec.action_space.sample())
        assert reward.shape == (2,) and np.all(np.isfinite(reward))
    finally:
        vec.close()
    sb3 = SubprocVecEnv([lambda: gymnasium.make(full_id) for _ in range(2)])
    try:
        sb3.seed(0)
        obs = sb3.reset()
        for _ in range(3):
            obs, reward, done, infos = sb3.step(np.zeros((2, 4), dtype=np.float32))
        assert obs.shape[0] == 2 and np.all(np.isfinite(reward))
        assert "reward_terms" in infos[0]
    finally:
        sb3.close()


# ----------------------------------------------------------------------------- lifetime


def _rss_kib() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError("no VmRSS in /proc/self/status")


@pytest.mark.slow
def test_fifty_robot_envs_leave_no_clients_and_no_memory_growth():
    import pybullet

    ids = []
    rss = {}
    for k in range(1, 51):
        env = make(ROBOT)
        env.reset(seed=k)
        env.step(np.zeros(4, dtype=np.float32))
        ids.append(env.unwrapped.client_id)
        env.close()
        env.close()  # twice is fine
        if k in (10, 50):
            rss[k] = _rss_kib()
    for cid in ids:
        assert not pybullet.getConnectionInfo(physicsClientId=cid)["isConnected"], cid
    growth_mib = (rss[50] - rss[10]) / 1024
    # 40 envs: about 0.75 MiB of allocator noise was measured; a 0.4 MiB-per-env leak
    # would add 16 MiB
    assert growth_mib < 4.0, growth_mib


def test_robot_env_reset_builds_a_new_world_and_close_disconnects():
    import pybullet

    env = make(ROBOT)
    env.reset(seed=0)
    first = env.unwrapped.loop.world
    env.reset(seed=0)  # not stepped: the world is reused
    assert env.unwrapped.loop.world is first
    env.step(np.zeros(4, dtype=np.float32))
    env.reset(seed=0)
    assert first.closed and env.unwrapped.loop.world is not first
    cid = env.unwrapped.client_id
    env.close()
    assert not pybullet.getConnectionInfo(physicsClientId=cid)["isConnected"]
    assert env.unwrapped.client_id is None


# ----------------------------------------------------------------------------- pickling


@pytest.mark.parametrize("task", ["circle", "regulation"])
@pytest.mark.parametrize("size", [{}, {"num_members": 10}, {"dim": 3}])
def test_tasks_pickle_and_unpickled_tasks_draw_and_refer_alike(task, size):
    import pickle

    from swarm_env.envs.tasks import circle_task, regulation_task

    spec = (circle_task if task == "circle" else regulation_task)(**size)
    copy = pickle.loads(pickle.dumps(spec))
    a = spec.initial_state(np.random.default_rng(4))
    b = copy.initial_state(np.random.default_rng(4))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    for t in (0.0, 1.3):
        ra = spec.make_reference(1.5, 40.0).sample(t)
        rb = copy.make_reference(1.5, 40.0).sample(t)
        assert same(vars(ra), vars(rb))
        assert ra.temperature == 1.5 and ra.potential == 40.0


@pytest.mark.parametrize("action_mode", ["virtual", "residual"])
def test_point_mass_env_pickles_and_the_copy_steps_exactly_like_the_original(action_mode):
    """Pickled mid-episode, after steps that saturated the bounded QP allocation, the copy
    gives the original's observations, rewards and infos bit for bit for 150 steps."""
    import pickle

    env = make(POINT, action_mode=action_mode)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    saturated = 0
    for _ in range(30):
        _, _, _, _, info = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        saturated += info["saturated"]
    if action_mode == "virtual":
        assert saturated > 0  # the QP (not only its pinv fast path) has run
    copy = pickle.loads(pickle.dumps(env))
    assert copy.unwrapped is not env.unwrapped
    for _ in range(150):
        a = rng.uniform(-1, 1, 4).astype(np.float32)
        out, out_copy = env.step(a), copy.step(a)
        assert same(out, out_copy)
        if out[2]:
            break
    env.close()
    copy.close()


def test_point_mass_safety_option_keeps_members_apart_and_is_counted():
    """safety=True: barrier rows act, no pair closes below the barrier distance, and the
    plain env on the same seed is a different (unconstrained) closed loop."""
    from swarm_env.scenarios.wmr_circle import DEFAULT_SAFETY

    safe = gymnasium.make(POINT, safety=True)
    plain = gymnasium.make(POINT)
    expert_safe, expert_plain = ExpertPolicy(safe), ExpertPolicy(plain)
    rows, closest, differs = 0, np.inf, False
    obs_s, _ = safe.reset(seed=3)
    obs_p, _ = plain.reset(seed=3)
    for _ in range(300):
        obs_s, _, term, trunc, info = safe.step(expert_safe.predict(obs_s)[0])
        obs_p, _, _, _, info_p = plain.step(expert_plain.predict(obs_p)[0])
        assert not (term or trunc) and np.isfinite(obs_s).all()
        rows += info["safety_rows"]
        closest = min(closest, info["min_distance"])
        differs |= not np.array_equal(obs_s, obs_p)
        assert info_p["safety_rows"] == 0
    assert rows > 0 and differs
    assert closest >= DEFAULT_SAFETY.distance - 0.02, closest
    with pytest.raises(ValueError, match="safety"):
        gymnasium.make(POINT, safety="yes")
    with pytest.raises(ValueError, match="plain allocation"):
        gymnasium.make_vec(POINT, num_envs=2, vectorization_mode="vector_entry_point", safety=True)
    safe.close()
    plain.close()


def test_the_registered_episode_length_is_the_specs():
    from swarm_env import envs
    from swarm_env.envs.spec import CONTROL_HZ, EPISODE_SECONDS, MAX_EPISODE_STEPS

    assert MAX_EPISODE_STEPS == int(EPISODE_SECONDS * CONTROL_HZ) == 1800
    assert envs.MAX_EPISODE_STEPS is MAX_EPISODE_STEPS  # one definition, re-exported
    for env_id in (envs.ROBOT_ENV_ID, envs.POINT_MASS_ENV_ID):
        assert gymnasium.spec(env_id).max_episode_steps == MAX_EPISODE_STEPS
