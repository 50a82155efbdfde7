"""Sliding laws (19)-(27) and references: the closed loop obeys s' = -k sat(s / eps)."""

import math

import numpy as np
import pytest

from swarm_env import (
    Circle,
    Constant,
    ControllerGains,
    FromCallable,
    Reference,
    Sinusoid,
    SlidingController,
    SwarmModel,
    SwarmParams,
)
from swarm_env.core.simulation import SwarmSimulation, initial_state


def fd(signal, t, h=1e-5):
    val = lambda s: np.asarray(signal(s)[0], dtype=float)  # noqa: E731
    rate = lambda s: np.asarray(signal(s)[1], dtype=float)  # noqa: E731
    return (val(t + h) - val(t - h)) / (2 * h), (rate(t + h) - rate(t - h)) / (2 * h)


@pytest.mark.parametrize(
    "signal",
    [
        Circle(5.0, 1.0),
        Circle(2.0, 0.7, center=(1.0, -2.0), phase=0.3, dim=3),
        Sinusoid(10.0, 3.0, 0.5, 0.2),
        FromCallable(lambda t: math.exp(0.3 * t) + t**2),
        FromCallable(lambda t: np.array([math.sin(t), math.cos(2 * t)])),
    ],
)
def test_reference_derivatives_match_finite_differences(signal):
    for t in (0.0, 0.7, 3.1):
        d1, d2 = fd(signal, t)
        _, rate, acc = signal(t)
        np.testing.assert_allclose(rate, d1, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(acc, d2, rtol=1e-4, atol=1e-4)


def test_constant_reference_has_zero_derivatives():
    val, rate, acc = Constant((1.0, 2.0))(3.0)
    np.testing.assert_allclose(val, [1.0, 2.0])
    assert not rate.any() and not acc.any()


def _sim(params, ref, gains, dt=1e-4, seed=0):
    sim = SwarmSimulation(
        SwarmModel(params), ref, controller=SlidingController(gains), dt=dt, allocation="pinv"
    )
    x0, v0 = initial_state(params.num_members, params.dim, np.random.default_rng(seed))
    sim.reset(x0, v0)
    return sim


@pytest.mark.parametrize("dim", [2, 3])
def test_sliding_variables_obey_reaching_law(dim):
    """With B u = nu exactly and no disturbance, ds/dt = -k sat(s / eps) for every channel."""
    rng = np.random.default_rng(1)
    m = 8
    params = SwarmParams(
        num_members=m,
        dim=dim,
        mass=rng.uniform(0.5, 2, m),
        damping=rng.uniform(0.1, 1, m),
        center_weights=rng.uniform(0.5, 2, m),
        energy_weights=rng.uniform(0.5, 2, m),
        potential_weights=rng.uniform(0.5, 2, m),
    )
    circle = Circle(3.0, 0.8, dim=dim)
    ref = Reference(circle, Sinusoid(2.0, 0.5, 1.0), Sinusoid(40.0, 5.0, 0.5))
    gains = ControllerGains()
    sim = _sim(params, ref, gains)
    for _ in range(3):
        rec = sim.step()
        s0 = rec.control.sliding
        k = np.array([gains.center_gain] * dim + [gains.temperature_gain, gains.potential_gain])
        expected = -k * np.clip(s0 / rec.control.layers, -1, 1)
        s1 = sim.control().control.sliding
        np.testing.assert_allclose((s1 - s0) / sim.dt, expected, rtol=2e-3, atol=0.01)


def test_regulation_reaches_boundary_layers():
    params = SwarmParams(num_members=10)
    ref = Reference.regulation(1.5, 60.0)
    sim = _sim(params, ref, ControllerGains(), dt=0.01, seed=3)
    in_layer = []
    for _ in range(1500):
        in_layer.append(sim.step().control.in_layer)
    in_layer = np.array(in_layer)
    assert not in_layer[0].all()  # starts outside, so the test means something
    assert in_layer[-500:].all()
    out = sim.model.outputs(sim.x, sim.v)
    assert abs(out.temperature - 1.5) < 0.01 and abs(out.potential - 60.0) < 0.1


def test_disturbance_is_rejected_within_layer_bound():
    """A matched disturbance d on every member: the center error stays O(eps d / (k lambda))."""
    from swarm_env.core.simulation import SinusoidalDisturbance

    params = SwarmParams(num_members=6)
    gains = ControllerGains()
    ref = Reference(Circle(), Constant(1.0), Constant(30.0))
    sim = SwarmSimulation(
        SwarmModel(params),
        ref,
        controller=SlidingController(gains),
        disturbance=SinusoidalDisturbance(2.0),
        dt=0.01,
    )
    x0, v0 = initial_state(6, 2, np.random.default_rng(0), center=(5, 0), velocity=(0, 5))
    sim.reset(x0, v0)
    errs = [np.linalg.norm(sim.step().control.center_error) for _ in range(2000)]
    bound = gains.center_layer * 2.0 / (gains.center_gain * gains.center_lambda)
    assert max(errs[-1000:]) <= 1.2 * bound


def test_sat_is_identity_inside_the_unit_layer_and_the_sign_outside():
    from swarm_env.core.sliding import sat

    s = np.array([-3.0, -1.0, -0.25, 0.0, 0.5, 1.0, 7.0])
    np.testing.assert_array_equal(sat(s), [-1.0, -1.0, -0.25, 0.0, 0.5, 1.0, 1.0])
    assert sat(0.3) == 0.3
