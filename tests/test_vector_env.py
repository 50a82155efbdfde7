"""The batched point-mass env against N single envs, and its batched parts against theirs."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import swarm_env  # noqa: F401  (registration)
from swarm_env.envs.vector import PointMassVectorEnv
from swarm_env.errors import InvalidValueError

POINT = "EnergeticSwarmPointMass-v0"


def make_pair(num_envs: int, **kwargs):
    batched = gymnasium.make_vec(
        POINT, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs
    )
    sync = gymnasium.make_vec(POINT, num_envs=num_envs, vectorization_mode="sync", **kwargs)
    return batched, sync


def assert_same_episodes(batched, sync, actions, seed, tol=1e-6):
    """Step both with ``actions`` (K, N, A) from reset(seed); return the episode ends seen."""
    ob, ib = batched.reset(seed=seed)
    os_, is_ = sync.reset(seed=seed)
    np.testing.assert_allclose(ob, os_, rtol=0, atol=tol)
    ends = 0
    for k, a in enumerate(actions):
        rb = batched.step(a)
        rs = sync.step(a)
        ends += int((rb[2] | rb[3]).sum())
        np.testing.assert_allclose(rb[0], rs[0], rtol=0, atol=tol, err_msg=f"obs, step {k}")
        np.testing.assert_allclose(rb[1], rs[1], rtol=0, atol=tol, err_msg=f"reward, step {k}")
        assert np.array_equal(rb[2], rs[2]), (k, rb[2], rs[2])
        assert np.array_equal(rb[3], rs[3]), (k, rb[3], rs[3])
        for key in ("temperature", "center_error", "t"):
            np.testing.assert_allclose(rb[4][key], rs[4][key], rtol=0, atol=tol)
        step = rs[4].get("_u_effort", np.zeros(len(a), dtype=bool))  # sub-envs that stepped
        assert np.array_equal(rb[4]["_u_effort"], step)
        if not step.any():
            continue
        np.testing.assert_allclose(rb[4]["u_effort"][step], rs[4]["u_effort"][step], rtol=1e-9)
        for key in ("saturated", "infeasible", "collision", "escaped"):
            assert np.array_equal(rb[4][key][step], rs[4][key][step]), (k, key)
        assert list(rb[4]["termination"][step]) == list(rs[4]["termination"][step])
    return ends


def test_make_vec_returns_the_batched_env():
    env = gymnasium.make_vec(POINT, num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(env.unwrapped, PointMassVectorEnv)
    assert env.num_envs == 3 and env.max_episode_steps == 1800
    assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert env.observation_space.shape == (3, 49) and env.action_space.shape == (3, 4)
    assert env.single_observation_space == gymnasium.make(POINT).observation_space
    env.close()


@pytest.mark.slow
def test_residual_episodes_with_time_limit_autoreset_match_single_envs():
    """Residual mode, random actions, 1900 steps: every sub-env truncates at 1800 and is
    reset on the next step (Gymnasium's NEXT_STEP autoreset) from its own generator."""
    batched, sync = make_pair(3, action_mode="residual")
    actions = np.random.default_rng(1).uniform(-1, 1, (1900, 3, 4)).astype(np.float32)
    ends = assert_same_episodes(batched, sync, actions, seed=20)
    assert ends == 3  # one truncation per sub-env
    batched.close()
    sync.close()


def test_virtual_episodes_with_terminations_match_single_envs():
    """Virtual mode, small random actions: escapes and collisions end episodes early."""
    batched, sync = make_pair(4, action_mode="virtual")
    actions = np.random.default_rng(2).uniform(-0.3, 0.3, (700, 4, 4)).astype(np.float32)
    ends = assert_same_episodes(batched, sync, actions, seed=7)
    assert ends >= 8
    batched.close()
    sync.close()


@pytest.mark.parametrize(
    "kwargs",
    [
        {"task": "regulation"},
        {"num_members": 10, "action_mode": "residual"},
        {"dim": 3, "action_mode": "residual"},
        {"task": "regulation", "dim": 1, "action_mode": "residual"},
        {"reward_weights": {"effort": 1e-2}, "collision_distance": 0.0, "arena_radius": 8.0},
    ],
)
def test_other_tasks_and_sizes_match_single_envs(kwargs):
    batched, sync = make_pair(2, max_episode_steps=100, **kwargs)
    shape = (150, 2, batched.single_action_space.shape[0])
    actions = np.random.default_rng(3).uniform(-1, 1, shape).astype(np.float32)
    assert_same_episodes(batched, sync, actions, seed=3)
    batched.close()
    sync.close()


def test_reset_options_and_mask_with_autoreset_disabled():
    env = PointMassVectorEnv(3, autoreset_mode=AutoresetMode.DISABLED, max_episode_steps=5)
    single = gymnasium.make(POINT)
    opts = {"temperature_target": 2.0}
    obs, info = env.reset(seed=[4, 5, 6], options=opts)
    ref, _ = single.reset(seed=5, options=opts)
    np.testing.assert_array_equal(obs[1], ref)
    zero = np.zeros((3, 4), dtype=np.float32)
    for _ in range(5):
        obs, _, _, truncated, info = env.step(zero)
    assert truncated.all()
    with pytest.raises(RuntimeError, match="reset_mask"):
        env.step(zero)
    mask = np.array([False, True, False])
    obs2, info2 = env.reset(seed=9, options={"reset_mask": mask})
    ref, _ = single.reset(seed=10)  # seed 9 + index 1
    np.testing.assert_array_equal(obs2[1], ref)
    np.testing.assert_array_equal(obs2[0], obs[0])  # not reset
    assert info2["_t"].tolist() == [False, True, False] and info2["t"][1] == 0.0
    with pytest.raises(RuntimeError, match="reset_mask"):
        env.step(zero)  # sub-envs 0 and 2 still ended
    env.close()


def test_bad_arguments_and_actions():
    with pytest.raises(TypeError, match="unknown make option"):
        PointMassVectorEnv(2, bogus=1)
    with pytest.raises(InvalidValueError, match="render"):
        PointMassVectorEnv(2, render_mode="rgb_array")
    with pytest.raises(ValueError, match="num_envs"):
        PointMassVectorEnv(0)
    with pytest.raises(ValueError, match="autoreset_mode"):
        PointMassVectorEnv(2, autoreset_mode="SameStep")
    env = PointMassVectorEnv(2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((2, 4)))
    env.reset(seed=0)
    with pytest.raises(InvalidValueError, match=r"shape \(2, 4\)"):
        env.step(np.zeros(4))
    bad = np.zeros((2, 4))
    bad[1, 2] = np.nan
    with pytest.raises(InvalidValueError, match=r"\[\[1, 2\]\]"):
        env.step(bad)
    env.close()


def test_batched_model_and_pinv_equal_the_single_ones():
    from swarm_env.allocation import allocate
    from swarm_env.core.model import SwarmModel
    from swarm_env.core.sliding import SlidingController, output_errors, sliding_law
    from swarm_env.envs.batched_model import BatchedSwarmModel, batched_pinv
    from swarm_env.envs.batched_task import BatchedReference
    from swarm_env.envs.tasks import circle_task

    task = circle_task(num_members=7, dim=3)
    single, batched = SwarmModel(task.params), BatchedSwarmModel(task.params)
    rng = np.random.default_rng(0)
    states = [task.initial_state(rng) for _ in range(16)]
    x = np.array([s[0] for s in states])
    v = np.array([s[1] for s in states])
    ev_b = batched.evaluate(x, v)
    nu = rng.normal(size=(16, 5)) * 3
    u_b, res_b, ok = batched_pinv(ev_b.effectiveness, nu, 1e-9)
    assert ok.all()
    ref = task.make_reference(1.0, task.potential_target)
    samples = [ref.sample(0.3 * i) for i in range(16)]
    ref_b = BatchedReference(
        np.array([s.center for s in samples]),
        np.array([s.center_rate for s in samples]),
        np.array([s.center_accel for s in samples]),
        np.ones(16),
        np.full(16, task.potential_target),
    )
    nu_b = sliding_law(task.gains, output_errors(ev_b, ref_b), ev_b.drift, ref_b)[0]
    ctrl = SlidingController(task.gains)
    for i in range(16):
        ev = single.evaluate(x[i], v[i])
        assert np.allclose(ev.outputs.center, ev_b.center[i], rtol=1e-13, atol=1e-13)
        assert ev.outputs.temperature == pytest.approx(ev_b.temperature[i], rel=1e-13)
        assert ev.outputs.potential == pytest.approx(ev_b.potential[i], rel=1e-13)
        assert ev.outputs.potential_rate == pytest.approx(ev_b.potential_rate[i], rel=1e-12)
        np.testing.assert_allclose(ev.interaction, ev_b.interaction[i], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ev.drift, ev_b.drift[i], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ev.effectiveness, ev_b.effectiveness[i], rtol=1e-13, atol=0)
        assert ev.min_distance == pytest.approx(ev_b.min_distance[i], rel=1e-13)
        res = allocate(ev.effectiveness, nu[i], method="pinv")
        np.testing.assert_allclose(res.u, u_b[i], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ctrl.compute(ev, samples[i]).nu, nu_b[i], rtol=1e-12, atol=1e-12)
    acc = single.acceleration(x[0], v[0], np.ones((7, 3)), np.ones((7, 3)))
    acc_b = batched.acceleration(x[:1], v[:1], np.ones((1, 7, 3)), np.ones((1, 1, 3)))
    np.testing.assert_allclose(acc, acc_b[0], rtol=1e-13, atol=1e-13)
