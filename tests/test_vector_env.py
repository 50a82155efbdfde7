"""The batched point-mass env against N single envs, and its batched parts against theirs."""

from __future__ import annotations

import math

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


def test_shared_step_functions_on_a_batch_equal_their_single_calls():
    """The functions both envs call give, on a batch, exactly what they give per swarm."""
    from swarm_env.core.references import Circle
    from swarm_env.core.simulation import SinusoidalDisturbance, rk4_step
    from swarm_env.envs.reward import (
        end_of_episode,
        force_summary,
        force_terms,
        squared_norm,
        state_terms,
        total_reward,
    )
    from swarm_env.envs.spec import DEFAULT_REWARD_WEIGHTS

    rng = np.random.default_rng(5)
    w = dict(DEFAULT_REWARD_WEIGHTS)
    n_env, m, n = 5, 4, 2
    e = rng.normal(size=(n_env, n))
    temp, pot = rng.uniform(0.5, 2, n_env), rng.uniform(10, 50, n_env)
    u = rng.normal(size=(n_env, m, n)) * 5
    bound = np.array([5.0, 30.0, 30.0, 30.0, 30.0])
    u[0, 1, 0] = 5.0  # saturated
    infeasible = np.array([True, False, True, False, False])
    terms = state_terms(w, squared_norm(e), temp, pot, 1.0, 30.0)
    effort, max_u, saturated = force_summary(u, bound)
    terms.update(force_terms(w, effort, saturated, infeasible))
    terms["termination"] = np.zeros(n_env)
    reward = total_reward(terms, w)
    assert saturated.tolist() == [True, False, False, False, False]
    for i in range(n_env):
        one = state_terms(w, squared_norm(e[i]), float(temp[i]), float(pot[i]), 1.0, 30.0)
        summary = force_summary(u[i], float(bound[i]))
        assert isinstance(summary[0], float) and isinstance(summary[2], bool)
        assert summary == (effort[i], max_u[i], saturated[i])
        one.update(force_terms(w, summary[0], summary[2], bool(infeasible[i])))
        one["termination"] = 0.0
        assert total_reward(one, w) == reward[i]
        assert all(one[key] == terms[key][i] for key in w)
    # collision first, escape only without one
    x = np.zeros((3, m, n))
    x[1, 0] = (9.0, 0.0)
    x[2, 0] = (9.0, 0.0)
    collision, escape = end_of_episode(
        np.array([0.1, 1.0, 0.1]), 0.4, x, np.zeros((3, n)), arena_radius=8.0
    )
    assert collision.tolist() == [True, False, True] and escape.tolist() == [False, True, False]
    assert end_of_episode(1.0, 0.4, x[1], np.zeros(n), 8.0) == (False, True)
    # RK4 on x'' = -x: batch equals per-swarm, fourth order
    x0, v0 = rng.normal(size=(n_env, m, n)), rng.normal(size=(n_env, m, n))

    def spring(xs, vs, tau):
        return -xs

    xb, vb, ab = rk4_step(x0, v0, 0.1, -x0, spring)
    for i in range(n_env):
        xi, vi, ai = rk4_step(x0[i], v0[i], 0.1, -x0[i], spring)
        assert np.array_equal(xi, xb[i]) and np.array_equal(vi, vb[i]) and np.array_equal(ai, ab[i])
    exact = x0 * np.cos(0.1) + v0 * np.sin(0.1)
    assert np.abs(xb - exact).max() < 1e-6
    # the circle and the sine disturbance: one formula for a float and an array of angles
    t = np.linspace(0.0, 12.0, 7)
    circle, dist = Circle(5.0, 1.0, dim=3), SinusoidalDisturbance(direction=(1.0, 1.0, 0.0))
    cos, sin = np.cos(circle.angle(t)), np.sin(circle.angle(t))
    batch = circle.at_angle(cos, sin)
    forces = dist.vectors(sin)
    for i, ti in enumerate(t):
        one = circle.at_angle(float(cos[i]), float(sin[i]))
        assert all(np.array_equal(a, b[i]) for a, b in zip(one, batch, strict=True))
        assert np.array_equal(dist.vectors(float(sin[i])), forces[i])
        ang = circle.angle(float(ti))
        want = circle.at_angle(math.cos(ang), math.sin(ang))
        assert all(np.array_equal(a, b) for a, b in zip(circle(float(ti)), want, strict=True))
        want = np.tile(dist.vectors(math.sin(dist.angle(float(ti)))), (m, 1))
        assert np.array_equal(dist(float(ti), m), want)
