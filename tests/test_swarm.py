"""Swarm model (1)-(8), (30): closed forms and finite-difference agreement."""

import numpy as np
import pytest

from swarm_env import CoincidentMembersError, SwarmModel, SwarmParams


def hetero_params(m: int, dim: int, rng: np.random.Generator) -> SwarmParams:
    """Every per-member field different, wbar, wtil and alpha not proportional (chi != 0)."""
    return SwarmParams(
        num_members=m,
        dim=dim,
        mass=rng.uniform(0.5, 2.0, m),
        input_gain=rng.uniform(0.5, 2.0, m),
        damping=rng.uniform(0.1, 1.0, m),
        repulsion=1.3,
        attraction=0.7,
        center_weights=rng.uniform(0.2, 2.0, m),
        energy_weights=rng.uniform(0.2, 2.0, m),
        potential_weights=rng.uniform(0.2, 2.0, m),
    )


def random_state(m, dim, rng):
    return rng.uniform(-3, 3, (m, dim)), rng.normal(size=(m, dim))


def output_vector(model, x, v):
    o = model.outputs(x, v)
    return np.concatenate([o.center_velocity, [o.temperature, o.potential_rate]])


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_drift_plus_bu_matches_finite_differences(dim, seed):
    rng = np.random.default_rng(seed)
    m = 7
    model = SwarmModel(hetero_params(m, dim, rng))
    x, v = random_state(m, dim, rng)
    u = rng.normal(scale=3.0, size=(m, dim))
    a = model.acceleration(x, v, u)
    # x(t) = x + v t + a t^2 / 2 has x'(0) = v and x''(0) = a, so the derivatives of
    # [vbar, T, J'] along it at t = 0 are exactly [xbar'', T', J''] of the model.
    h = 1e-5
    fwd = output_vector(model, x + v * h + a * h * h / 2, v + a * h)
    bwd = output_vector(model, x - v * h + a * h * h / 2, v - a * h)
    fd = (fwd - bwd) / (2 * h)
    ev = model.evaluate(x, v)
    analytic = ev.drift + ev.effectiveness @ u.reshape(-1)
    np.testing.assert_allclose(analytic, fd, rtol=1e-6, atol=1e-6)
    # the second difference of J itself gives J'' too
    k = 2e-4
    jj = [model.outputs(x + v * s + a * s * s / 2, v + a * s).potential for s in (-k, 0, k)]
    np.testing.assert_allclose((jj[0] - 2 * jj[1] + jj[2]) / k**2, analytic[-1], rtol=1e-5)


@pytest.mark.parametrize("dim", [2, 3])
def test_drift_equals_errata_closed_forms(dim):
    """zeta (21), (sigma + psi)/M and xi (28) written out term by term."""
    rng = np.random.default_rng(5)
    m = 6
    p = hetero_params(m, dim, rng)
    model = SwarmModel(p)
    x, v = random_state(m, dim, rng)
    uin = model.interaction(x)
    g = p.input_gain / p.mass
    br = p.damping / p.mass
    wb, wt, al = p.center_weights, p.energy_weights, p.potential_weights
    W, Wt = wb.sum(), wt.sum()
    xbar, vbar = wb @ x / W, wb @ v / W
    chi = al @ (x - xbar) / W
    zeta = (wb * g) @ uin / W - (wb * br) @ v / W
    sigma = np.sum(g * wt * np.sum(uin * v, 1)) - (Wt / W) * vbar @ ((g * wb) @ uin)
    psi = (Wt / W) * vbar @ ((wb * br) @ v) - np.sum(wt * br * np.sum(v * v, 1))
    xi = (
        np.sum(al * np.sum((v - vbar) ** 2, 1))
        + np.sum((al[:, None] * g[:, None] * (x - xbar) - (wb * g)[:, None] * chi) * uin)
        - np.sum((al[:, None] * br[:, None] * (x - xbar) - (wb * br)[:, None] * chi) * v)
    )
    drift = model.output_drift(x, v)
    np.testing.assert_allclose(drift, np.concatenate([zeta, [(sigma + psi) / m, xi]]), rtol=1e-12)
    # the B rows written out (30)
    B = model.effectiveness(x, v)
    bt = (g[:, None] / m) * (wt[:, None] * v - (Wt / W) * wb[:, None] * vbar)
    bj = g[:, None] * (al[:, None] * (x - xbar) - wb[:, None] * chi)
    np.testing.assert_allclose(B[dim], bt.reshape(-1), rtol=1e-12)
    np.testing.assert_allclose(B[dim + 1], bj.reshape(-1), rtol=1e-12)
    bc = np.kron((wb / W * g)[None, :], np.eye(dim))
    np.testing.assert_allclose(B[:dim], bc, rtol=1e-12)


def test_outputs_closed_form_and_shapes():
    p = SwarmParams(num_members=3, dim=2, center_weights=[1, 1, 2])
    model = SwarmModel(p)
    x = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 4.0]])
    v = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    o = model.outputs(x, v)
    np.testing.assert_allclose(o.center, [0.5, 2.0])
    np.testing.assert_allclose(o.center_velocity, [0.25, 0.0])
    # E_k = 1/2, E_b = 1/2 * 3 * 0.0625
    assert o.temperature == pytest.approx((0.5 - 1.5 * 0.0625) / 3)
    assert o.potential == pytest.approx(0.5 * (4.25 + 6.25 + 4.25))
    assert model.effectiveness(x, v).shape == (4, 6)
    assert model.output_drift(x, v).shape == (4,)


def test_interaction_pair_equilibrium_and_third_law():
    p = SwarmParams(num_members=2, dim=2, repulsion=1.0, attraction=0.5)
    model = SwarmModel(p)
    r_eq = p.equilibrium_distance
    assert r_eq == pytest.approx(2.0)
    x = np.array([[0.0, 0.0], [r_eq, 0.0]])
    np.testing.assert_allclose(model.interaction(x), 0.0, atol=1e-15)
    # closer than equilibrium: members pushed apart with magnitude A/r - B
    x = np.array([[0.0, 0.0], [1.0, 0.0]])
    np.testing.assert_allclose(model.interaction(x), [[-0.5, 0.0], [0.5, 0.0]])
    rng = np.random.default_rng(3)
    model = SwarmModel(hetero_params(9, 3, rng))
    f = model.interaction(rng.normal(size=(9, 3)))
    np.testing.assert_allclose(f.sum(axis=0), 0.0, atol=1e-10)


def test_vectorised_interaction_matches_pair_loop():
    rng = np.random.default_rng(4)
    p = hetero_params(8, 2, rng)
    model = SwarmModel(p)
    x = rng.normal(size=(8, 2))
    ref = np.zeros_like(x)
    for i in range(8):
        for j in range(8):
            if i != j:
                r = np.linalg.norm(x[i] - x[j])
                ref[i] += (p.repulsion / r**2 - p.attraction / r) * (x[i] - x[j])
    np.testing.assert_allclose(model.interaction(x), ref, rtol=1e-12)


def test_dim_one_works():
    model = SwarmModel(SwarmParams(num_members=3, dim=1))
    x, v = np.array([[0.0], [1.0], [3.0]]), np.array([[1.0], [0.0], [-1.0]])
    ev = model.evaluate(x, v)
    assert ev.effectiveness.shape == (3, 3)
    assert np.all(np.isfinite(ev.drift))


def test_coincident_members_raise_clear_error():
    model = SwarmModel(SwarmParams(num_members=3))
    x = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 1.0]])
    with pytest.raises(CoincidentMembersError, match="members 1 and 2 coincide"):
        model.interaction(x)


def test_rank_deficient_rows_are_zero_not_nan():
    model = SwarmModel(SwarmParams(num_members=4))
    x = np.random.default_rng(0).normal(size=(4, 2))
    v = np.tile([1.0, -2.0], (4, 1))  # all alike: T = 0 and its row vanishes
    B = model.effectiveness(x, v)
    assert np.all(np.isfinite(B))
    np.testing.assert_allclose(B[2], 0.0, atol=1e-15)
    assert model.outputs(x, v).temperature == pytest.approx(0.0, abs=1e-15)


def test_bad_state_shape_names_argument():
    model = SwarmModel(SwarmParams(num_members=4))
    with pytest.raises(ValueError, match=r"x must have shape \(4, 2\)"):
        model.interaction(np.zeros((3, 2)))


def test_acceleration_is_eq1_term_by_term_with_unequal_masses_and_disturbance():
    """m_i a_i = h_i (u_in_i + u_i) - b_i v_i + d_i, member by member, pair sum written out."""
    rng = np.random.default_rng(11)
    m, dim = 5, 2
    params = hetero_params(m, dim, rng)
    model = SwarmModel(params)
    x, v = random_state(m, dim, rng)
    u = rng.normal(size=(m, dim))
    d = rng.normal(scale=2.0, size=(m, dim))
    a = model.acceleration(x, v, u, d)
    for i in range(m):
        u_in = np.zeros(dim)
        for j in range(m):
            if j != i:
                r = np.linalg.norm(x[i] - x[j])
                u_in += (params.repulsion / r**2 - params.attraction / r) * (x[i] - x[j])
        rhs = params.input_gain[i] * (u_in + u[i]) - params.damping[i] * v[i] + d[i]
        np.testing.assert_allclose(params.mass[i] * a[i], rhs, rtol=1e-12, atol=1e-12)


def test_potential_rate_is_the_time_derivative_of_the_potential():
    rng = np.random.default_rng(12)
    model = SwarmModel(hetero_params(6, 3, rng))
    x, v = random_state(6, 3, rng)
    h = 1e-6
    fd = (model.outputs(x + h * v, v).potential - model.outputs(x - h * v, v).potential) / (2 * h)
    np.testing.assert_allclose(model.outputs(x, v).potential_rate, fd, rtol=1e-7)


@pytest.mark.parametrize("m", [64, 257])
def test_compiled_interaction_equals_the_numpy_law(m, monkeypatch):
    from swarm_env.core import kernels

    assert kernels.available()
    params = SwarmParams(num_members=m, repulsion=3.0, attraction=0.7)
    model = SwarmModel(params)
    x = np.random.default_rng(m).uniform(-10.0, 10.0, (m, 2))
    fast, d_fast = model._interaction(x)
    monkeypatch.setattr(kernels, "KERNEL_FROM", 10**9)  # the numpy law
    slow, d_slow = model._interaction(x)
    np.testing.assert_allclose(fast, slow, rtol=1e-10, atol=1e-10 * np.abs(slow).max())
    assert d_fast == pytest.approx(d_slow, rel=1e-12)
    x[5] = x[9]  # coincident members are still refused
    with pytest.raises(CoincidentMembersError):
        model._interaction(x)


@pytest.mark.parametrize("m", [5, 64, 257])
def test_interaction_rate_is_the_derivative_along_the_motion(m, monkeypatch):
    """d u_in / dt by central differences along ``x + s v``, numpy law and compiled kernel
    (from 64 members) alike, in the plane and in space."""
    from swarm_env.core import kernels

    rng = np.random.default_rng(m)
    for dim in (2, 3):
        model = SwarmModel(SwarmParams(num_members=m, dim=dim, repulsion=3.0, attraction=0.7))
        x = rng.uniform(-10.0, 10.0, (m, dim))
        v = rng.normal(size=(m, dim))
        rate = model.interaction_rate(x, v)
        h = 1e-6
        fd = (model.interaction(x + h * v) - model.interaction(x - h * v)) / (2 * h)
        np.testing.assert_allclose(rate, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())
        monkeypatch.setattr(kernels, "KERNEL_FROM", 10**9)  # the numpy law
        slow = model.interaction_rate(x, v)
        monkeypatch.undo()
        np.testing.assert_allclose(rate, slow, rtol=1e-10, atol=1e-12 * np.abs(slow).max())


@pytest.mark.parametrize("m", [2, 65, 400])
def test_the_planes_vectorised_kernel_is_the_scalar_kernel_to_rounding(m):
    """The plane's kernel (SIMD sums over every other member) against the scalar kernel
    (each pair once, both members) on the same members with a zero third coordinate:
    the same forces to rounding, the same smallest distance, 0 for coincident members."""
    from swarm_env.core import kernels

    x = np.random.default_rng(m).uniform(-10.0, 10.0, (m, 2))
    plane, d_plane = kernels.pair_interaction(x, 3.0, 0.7)
    space, d_space = kernels.pair_interaction(np.hstack([x, np.zeros((m, 1))]), 3.0, 0.7)
    np.testing.assert_allclose(plane, space[:, :2], rtol=1e-12, atol=1e-13 * np.abs(space).max())
    assert np.all(space[:, 2] == 0.0)
    assert d_plane == pytest.approx(d_space, rel=1e-14)
    x[m - 1] = x[0]
    assert kernels.pair_interaction(x, 3.0, 0.7)[1] == 0.0
