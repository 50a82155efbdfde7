"""Pairwise barriers and acceleration limits of the safe allocation (numpy, no engine)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from swarm_env.core.model import SwarmModel
from swarm_env.core.params import SwarmParams
from swarm_env.core.references import Reference
from swarm_env.core.safety import (
    SafetyConfig,
    acceleration_bounds,
    barrier_margin,
    barrier_rows,
    free_acceleration,
    free_jerk,
    hold_lead,
)
from swarm_env.core.simulation import SwarmSimulation, initial_state, rk4_step
from swarm_env.errors import InvalidValueError


def _state(seed: int, m: int = 6):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-2.0, 2.0, (m, 2))
    v = rng.normal(scale=2.0, size=(m, 2))
    gain = rng.uniform(0.5, 2.0, m)
    a_free = rng.normal(scale=3.0, size=(m, 2))
    return x, v, gain, a_free


@pytest.mark.parametrize("seed", range(4))
def test_barrier_row_is_the_second_order_condition(seed):
    # h - G u, times 2|dx|, must equal b'' + 2 alpha b' + alpha^2 b for b = |dx|^2 - D^2,
    # with b' and b'' taken by finite differences along x + v t + a t^2 / 2.
    x, v, gain, a_free = _state(seed)
    cfg = SafetyConfig(distance=0.7, rate=2.5, approach_rate=6.0)
    k = x.size
    G, h, pairs = barrier_rows(x, v, a_free, gain, cfg, np.full(k, -np.inf), np.full(k, np.inf))
    G = G.toarray()  # sparse CSR rows
    assert G.shape == (15, k) and pairs.shape == (15, 2)
    u = np.random.default_rng(seed + 9).normal(size=k)
    a = a_free + gain[:, None] * u.reshape(x.shape)

    def barrier(t, i, j):
        xt = x + v * t + 0.5 * a * t * t
        return float(np.sum((xt[i] - xt[j]) ** 2) - cfg.distance**2)

    eps = 1e-4
    for row, (i, j) in enumerate(pairs):
        b0 = barrier(0.0, i, j)
        b1 = (barrier(eps, i, j) - barrier(-eps, i, j)) / (2 * eps)
        b2 = (barrier(eps, i, j) - 2 * b0 + barrier(-eps, i, j)) / eps**2
        a1, a2 = cfg.approach_rate, cfg.rate
        expected = b2 + (a1 + a2) * b1 + a1 * a2 * b0
        r = np.linalg.norm(x[i] - x[j])
        assert 2 * r * (h[row] - G[row] @ u) == pytest.approx(expected, rel=1e-6, abs=1e-6)
        # only the pair's own forces enter, along the line between them
        others = np.ones(x.shape[0], dtype=bool)
        others[[i, j]] = False
        assert not G[row].reshape(x.shape)[others].any()


@pytest.mark.parametrize("seed", range(3))
def test_held_barrier_row_is_the_condition_at_the_lead(seed):
    """With the forces held over ``dt``, ``2 |dx| S (h - G u)`` is ``L + tau L'`` (``L =
    b'' + (a1 + a2) b' + a1 a2 b``, ``S = 1 + tau (a1 + a2)``), ``L'`` taken by central
    differences along the model's own flow with ``u`` held (interaction and damping on,
    uneven masses), and ``tau`` the closed form of :func:`hold_lead`."""
    rng = np.random.default_rng(seed)
    m, dt = 7, 1 / 60
    params = SwarmParams(
        num_members=m, mass=rng.uniform(0.5, 2.0, m), damping=rng.uniform(0.2, 1.0, m)
    )
    model = SwarmModel(params)
    x = rng.uniform(-3.0, 3.0, (m, 2))
    v = rng.normal(scale=2.0, size=(m, 2))
    u = rng.normal(size=(m, 2))
    cfg = SafetyConfig(distance=0.6, rate=3.0, approach_rate=8.0)
    a0 = free_acceleration(
        model.gain, model.damping_rate, params.mass, v, model.interaction(x), None
    )
    j0 = free_jerk(model.gain, model.damping_rate, a0, model.interaction_rate(x, v))
    inf = np.full(2 * m, np.inf)
    G, h, pairs = barrier_rows(
        x, v, a0, model.gain, cfg, -inf, inf, hold=dt, jerk_free=j0, damping_rate=model.damping_rate
    )
    G = G.toarray()
    a1, a2 = cfg.first_rate, cfg.rate
    tau = hold_lead(dt, a2)
    # the lead weighs the hold by e^(a2 s): int s e^(a2 s) ds / int e^(a2 s) ds
    s = np.linspace(0.0, dt, 20001)
    w = np.exp(a2 * s)
    assert tau == pytest.approx(np.trapezoid(s * w, s) / np.trapezoid(w, s), rel=1e-8)
    assert 0.5 * dt < tau < 0.51 * dt

    def flow(t, steps=8):
        xs, vs, hh = x.copy(), v.copy(), t / steps
        for _ in range(steps):
            acc = model.acceleration(xs, vs, u)
            xs, vs, _ = rk4_step(xs, vs, hh, acc, lambda a, b, _: model.acceleration(a, b, u))
        return xs, vs

    def cond(xs, vs, i, j):
        acc = model.acceleration(xs, vs, u)
        dx, dv, da = xs[i] - xs[j], vs[i] - vs[j], acc[i] - acc[j]
        b = dx @ dx - cfg.distance**2
        return 2 * dv @ dv + 2 * dx @ da + (a1 + a2) * 2 * dx @ dv + a1 * a2 * b

    eps = 1e-5  # the close pairs' repulsion has large higher derivatives
    (xp, vp), (xm, vm) = flow(eps), flow(-eps)
    for row, (i, j) in enumerate(pairs):
        lead = cond(x, v, i, j) + tau * (cond(xp, vp, i, j) - cond(xm, vm, i, j)) / (2 * eps)
        r = np.linalg.norm(x[i] - x[j])
        got = 2 * r * (1 + tau * (a1 + a2)) * (h[row] - G[row] @ u.ravel())
        assert got == pytest.approx(lead, rel=1e-7, abs=1e-7)
    # without a hold the row is the instant's
    G0, h0, _ = barrier_rows(x, v, a0, model.gain, cfg, -inf, inf)
    G1, h1, _ = barrier_rows(x, v, a0, model.gain, cfg, -inf, inf, hold=0.0, jerk_free=j0)
    assert np.array_equal(h0, h1) and np.array_equal(G0.toarray(), G1.toarray())
    with pytest.raises(InvalidValueError, match="jerk_free"):
        barrier_rows(x, v, a0, model.gain, cfg, -inf, inf, hold=dt)


@pytest.mark.parametrize("hold", [0.0, 0.05])
def test_dropped_rows_cannot_be_violated_within_the_box(hold):
    for seed in range(10):
        x, v, gain, a_free = _state(seed, m=8)
        cfg = SafetyConfig(distance=0.6, rate=3.0)
        k = x.size
        lo, hi = np.full(k, -4.0), np.full(k, 3.0)
        rng = np.random.default_rng(seed)
        held = {}
        if hold:
            held = {
                "hold": hold,
                "jerk_free": rng.normal(scale=10.0, size=x.shape),
                "damping_rate": rng.uniform(0.0, 2.0, x.shape[0]),
            }
        kept = barrier_rows(x, v, a_free, gain, cfg, lo, hi, **held)
        full, h_all, pairs_all = barrier_rows(
            x, v, a_free, gain, cfg, np.full(k, -np.inf), np.full(k, np.inf), **held
        )
        full = full.toarray()
        kept_pairs = set() if kept is None else {tuple(p) for p in kept[2]}
        for row, pair in enumerate(map(tuple, pairs_all)):
            # the largest value of the row's left side over the box, by an LP
            worst = -linprog(-full[row], bounds=list(zip(lo, hi, strict=True)), method="highs").fun
            if worst > h_all[row] + 1e-9:
                assert pair in kept_pairs  # a row the box can violate is never dropped


def test_acceleration_bounds_keep_every_axis_within_the_limit():
    rng = np.random.default_rng(4)
    a_free = rng.normal(scale=8.0, size=(6, 2))
    gain = rng.uniform(0.5, 2.0, 6)
    lo, hi = acceleration_bounds(a_free, gain, 10.0, np.full(12, -17.0), np.full(12, 17.0))
    assert np.all(lo <= hi) and np.all(lo >= -17.0) and np.all(hi <= 17.0)
    g = np.repeat(gain, 2)
    af = a_free.ravel()
    reachable = (af + g * hi >= -10.0) & (af + g * lo <= 10.0)
    for u in (lo, hi):
        acc = af + g * u
        assert np.all(np.abs(acc[reachable]) <= 10.0 + 1e-12)
    # an axis too fast for the full force is pinned at the bound that slows it most
    big = np.array([[40.0, 0.0]])
    lo, hi = acceleration_bounds(big, np.ones(1), 10.0, np.full(2, -17.0), np.full(2, 17.0))
    assert lo[0] == hi[0] == -17.0


def test_safety_config_validates():
    with pytest.raises(InvalidValueError, match="distance"):
        SafetyConfig(distance=0.0)
    with pytest.raises(InvalidValueError, match="rate"):
        SafetyConfig(rate=-1.0)
    with pytest.raises(InvalidValueError, match="acceleration"):
        SafetyConfig(acceleration=float("nan"))
    with pytest.raises(InvalidValueError, match="sampled must be True, False or None"):
        SafetyConfig(sampled="yes")


def test_the_hold_is_asked_of_the_point_masses_and_not_of_the_robots(monkeypatch):
    """``sampled=None``: the swarm model's own loop passes the control period as the hold
    (and the jerks) to the barrier rows, the robots' two-loop scheme the instant's
    condition (its D keeps a tracking margin); an explicit True or False is kept."""
    import dataclasses

    import swarm_env.core.simulation as simulation
    from swarm_env.scenarios.wmr_circle import WmrConfig, build_simulation, build_two_loop

    holds = []
    rows = simulation.barrier_rows

    def spy(*args, **held):
        holds.append(held.get("hold", 0.0))
        return rows(*args, **held)

    monkeypatch.setattr(simulation, "barrier_rows", spy)
    config = WmrConfig(seed=0)
    sim = build_simulation(config)
    sim.reset(*config.initial_state(np.random.default_rng(0)))
    sim.step()
    assert holds == [pytest.approx(1 / 60)]
    loop = build_two_loop(config)
    try:
        assert loop.sim.safety.sampled is False
    finally:
        loop.world.close()
    forced = dataclasses.replace(config, safety=dataclasses.replace(config.safety, sampled=True))
    loop = build_two_loop(forced)
    try:
        assert loop.sim.safety.sampled is True
    finally:
        loop.world.close()


def _pair(safety, potential: float = 0.04):
    """Two members whose potential target J_des = d^2 / 4 asks them to d = 0.4 m apart."""
    params = SwarmParams(num_members=2, repulsion=0.0, attraction=0.0, damping=0.5)
    sim = SwarmSimulation(
        SwarmModel(params),
        Reference.regulation(0.5, potential, 2),
        dt=1 / 60,
        allocation="qp",
        bounds=20.0,
        safety=safety,
    )
    sim.reset(np.array([[-1.5, 0.0], [1.5, 0.0]]), np.array([[1.0, 0.5], [-1.0, -0.5]]))
    return sim


def test_barrier_wins_over_a_target_that_brings_a_pair_together():
    closest, counts = {}, {}
    for name, safety in (("plain", None), ("safe", SafetyConfig(distance=1.0, rate=3.0))):
        sim = _pair(safety)
        dmin, statuses = np.inf, []
        for _ in range(600):
            rec = sim.step()
            dmin = min(dmin, rec.evaluation.min_distance)
            statuses.append(rec.allocation.status)
            assert rec.allocation.inequality_violation <= 1e-9
            if name == "safe" and rec.evaluation.min_distance < 1.5:
                assert rec.safety_rows == 1  # the pair's barrier was in the QP
        closest[name] = dmin
        counts[name] = statuses.count("overridden")
    assert closest["plain"] < 0.5  # the paper's allocation drives them to 0.4 m
    assert closest["safe"] >= 1.0 - 0.02  # discrete-time slack of a 60 Hz zero-order hold
    # the barrier and B u = nu conflict at the barrier's edge: those steps say so
    assert counts["plain"] == 0 and counts["safe"] > 100


def test_safety_needs_a_safety_config():
    with pytest.raises(TypeError, match="SafetyConfig"):
        _pair(safety=0.6)


def test_traction_rows_bound_forward_and_braking_acceleration_less_while_turning():
    from swarm_env.core.safety import traction_rows

    rng = np.random.default_rng(8)
    v = rng.normal(scale=3.0, size=(5, 2))
    v[4] = (0.1, 0.1)  # too slow to have a direction: exempt
    a_free = rng.normal(scale=2.0, size=(5, 2))
    gain = rng.uniform(0.5, 2.0, 5)
    cfg = SafetyConfig(forward=5.0, turn_coupling=0.7)
    G, h, ids = traction_rows(v, a_free, gain, cfg)
    G = G.toarray()
    assert G.shape == (16, 10)  # four rows for each of the four moving members
    # a row's id names its member and sign pair: distinct, and the member is its columns'
    assert np.unique(ids).size == 16
    np.testing.assert_array_equal(np.abs(G).argmax(axis=1) // 2, ids % 5)
    t = v / np.linalg.norm(v, axis=1)[:, None]
    n = np.stack([-t[:, 1], t[:, 0]], axis=1)
    for _ in range(200):
        u = rng.normal(scale=3.0, size=10)
        a = a_free + gain[:, None] * u.reshape(5, 2)
        budget = np.abs(np.einsum("ij,ij->i", a, t)) + 0.7 * np.abs(np.einsum("ij,ij->i", a, n))
        rows_ok = G @ u <= h + 1e-12
        moving = 4  # rows are ordered sign-major: member i's rows are i, i + 4, ...
        for i in range(moving):
            assert rows_ok[i::moving].all() == (budget[i] <= 5.0)
    assert traction_rows(v, a_free, gain, SafetyConfig()) is None  # no limit set


@pytest.mark.parametrize("seed", range(3))
def test_barrier_margin_is_b_dot_plus_alpha_b(seed):
    # psi = b' + alpha b of every pair, with b' by central differences along x + v t
    x, v, _, _ = _state(seed)
    distance, rate = 0.7, 8.0
    psi, i, j = barrier_margin(x, v, distance, rate)
    eps = 1e-6

    def b(t):
        dx = (x[i] + v[i] * t) - (x[j] + v[j] * t)
        return np.einsum("pk,pk->p", dx, dx) - distance**2

    expected = (b(eps) - b(-eps)) / (2 * eps) + rate * b(0.0)
    np.testing.assert_allclose(psi, expected, rtol=1e-7, atol=1e-6)


def test_initial_states_drawn_in_the_barriers_safe_set():
    kwargs = dict(radius=3.0, min_distance=1.0, speed=1.0)
    redrawn = 0
    for seed in range(40):
        plain = initial_state(6, 2, np.random.default_rng(seed), **kwargs)
        x, v = initial_state(6, 2, np.random.default_rng(seed), barrier=(0.6, 3.0), **kwargs)
        assert barrier_margin(x, v, 0.6, 3.0)[0].min() >= 0.0
        psi_plain = barrier_margin(*plain, 0.6, 3.0)[0]
        if psi_plain.size == 0 or psi_plain.min() >= 0.0:  # a first draw that passes is kept
            assert np.array_equal(x, plain[0]) and np.array_equal(v, plain[1])
        else:
            redrawn += 1
    assert 0 < redrawn < 40  # the condition binds on some draws, not all
    # a barrier wider than the placement's spacing: every start would be outside its set
    with pytest.raises(InvalidValueError, match="must be below min_distance"):
        initial_state(6, 2, np.random.default_rng(0), barrier=(7.0, 3.0), radius=3.0, speed=0.0)
    with pytest.raises(InvalidValueError, match="barrier D"):
        initial_state(6, 2, np.random.default_rng(0), barrier=(-1.0, 3.0), **kwargs)


def test_wmr_circle_starts_are_in_the_default_barriers_safe_set():
    from swarm_env.scenarios.wmr_circle import DEFAULT_SAFETY, WmrConfig

    cfg = DEFAULT_SAFETY
    for seed in (0, 1050, 2):
        for safety in (DEFAULT_SAFETY, None):  # the plain allocation starts the same
            x, v = WmrConfig(seed=seed, safety=safety).initial_state(np.random.default_rng(seed))
            psi = barrier_margin(x, v, cfg.distance, cfg.approach_rate)[0]
            assert psi.size == 0 or psi.min() >= 0.0


def test_barrier_margin_neighbour_search_finds_every_negative_pair():
    # all pairs by brute force against the k-d tree's pairs within the reach r*
    rng = np.random.default_rng(3)
    m = 400
    x = rng.uniform(-15.0, 15.0, (m, 2))
    v = rng.normal(scale=1.5, size=(m, 2))
    psi, i, j = barrier_margin(x, v, 0.6, 8.0)
    ii, jj = np.triu_indices(m, 1)
    dx, dv = x[ii] - x[jj], v[ii] - v[jj]
    full = 2 * np.einsum("pk,pk->p", dx, dv) + 8.0 * (np.einsum("pk,pk->p", dx, dx) - 0.36)
    assert i.size < ii.size // 4  # the search prunes most pairs
    neg = set(zip(ii[full < 0].tolist(), jj[full < 0].tolist(), strict=True))
    assert neg and neg <= set(zip(i.tolist(), j.tolist(), strict=True))
    lookup = dict(zip(zip(ii.tolist(), jj.tolist(), strict=True), full, strict=True))
    np.testing.assert_allclose(
        psi, [lookup[p] for p in zip(i.tolist(), j.tolist(), strict=True)], rtol=1e-12
    )


@pytest.mark.parametrize(
    "m, spread, hold", [(45, False, 0.0), (120, False, 0.0), (300, True, 0.0), (120, False, 0.05),
                        (300, True, 1 / 60)]
)  # fmt: skip
@pytest.mark.parametrize("search", ["kernel", "reach"])
def test_barrier_rows_neighbour_search_equals_all_pairs(m, spread, hold, search, monkeypatch):
    """The compiled every-pair test and, without it, the per-member reaches find every
    row the all-pairs construction keeps (and nothing it does not), also with a few fast
    members and uneven gains (``spread``), and with the forces held (the rows' lead, with
    jerks and damping)."""
    import swarm_env.core.safety as safety

    if search == "reach":
        monkeypatch.setattr(safety.kernels, "available", lambda: False)

    rng = np.random.default_rng(m)
    x = rng.uniform(-0.6, 0.6, (m, 2)) * np.sqrt(m)
    v = rng.normal(scale=1.0, size=(m, 2))
    a_free = rng.normal(scale=1.0, size=(m, 2))
    gain = np.ones(m)
    if spread:
        x *= 2.0
        v[: m // 20] *= 6.0  # a few members far faster than the rest
        gain = rng.uniform(0.5, 1.5, m)
    lo, hi = np.full(2 * m, -17.0), np.full(2 * m, 17.0)
    cfg = SafetyConfig(distance=0.6, rate=3.0, approach_rate=8.0)
    held = {}
    if hold:
        held = {
            "hold": hold,
            "jerk_free": rng.normal(scale=20.0, size=(m, 2)),
            "damping_rate": rng.uniform(0.0, 2.0, m),
        }
    G, h, pairs = barrier_rows(x, v, a_free, gain, cfg, lo, hi, **held)
    monkeypatch.setattr(safety, "ALL_PAIRS_BELOW", 10**9)  # every pair, no search
    G_all, h_all, pairs_all = barrier_rows(x, v, a_free, gain, cfg, lo, hi, **held)
    assert pairs.shape[0] < m * (m - 1) // 2
    np.testing.assert_array_equal(pairs, pairs_all)
    np.testing.assert_allclose(h, h_all, rtol=1e-12)
    np.testing.assert_allclose(G.toarray(), G_all.toarray(), rtol=1e-12)
    assert G.nnz == 4 * pairs.shape[0]  # two members x two axes a row


@pytest.mark.parametrize("m", [2, 6, 20, 100, 300, 1000])
def test_placement_succeeds_at_every_member_count(m):
    from scipy.spatial import cKDTree

    from swarm_env.scenarios.scaling import MemberScale

    radius = 3.0 * MemberScale(6, m).length
    x, v = initial_state(
        m, 2, np.random.default_rng(m), radius=radius, min_distance=1.0,
        center=np.array([5.0, 0.0]), velocity=np.array([0.0, 5.0]), barrier=(0.6, 8.0),
    )  # fmt: skip
    assert x.shape == v.shape == (m, 2)
    assert np.linalg.norm(x - [5.0, 0.0], axis=1).max() <= radius + 1e-12
    assert cKDTree(x).query(x, k=2)[0][:, 1].min() >= 1.0 - 1e-12
    psi = barrier_margin(x, v, 0.6, 8.0)[0]
    assert psi.size == 0 or psi.min() >= 0.0
    assert np.isfinite(v).all()


def test_placement_refuses_a_ball_too_small_and_names_the_radius():
    from swarm_env.core.placement import required_radius

    need = required_radius(40, 2, 1.0)
    with pytest.raises(InvalidValueError, match=f"radius of at least {need:.3g} m"):
        initial_state(40, 2, np.random.default_rng(0), radius=3.0, min_distance=1.0)
    x, _ = initial_state(40, 2, np.random.default_rng(0), radius=need, min_distance=1.0)
    assert x.shape == (40, 2)


def test_speed_rows_are_the_speed_barriers_first_order_condition():
    from swarm_env.core.safety import speed_rows

    rng = np.random.default_rng(5)
    m = 40
    v = rng.normal(scale=4.0, size=(m, 2))
    a_free = rng.normal(scale=2.0, size=(m, 2))
    gain = rng.uniform(0.5, 2.0, m)
    cfg = SafetyConfig(speed=6.0, min_speed=1.0, speed_rate=5.0)
    G, h, ids = speed_rows(v, a_free, gain, cfg, reach=np.inf)
    assert G.shape == (2 * m, 2 * m)  # both limits of every member (unbounded reach)
    np.testing.assert_array_equal(ids, np.arange(2 * m))  # limit * M + member
    G = G.toarray()
    for _ in range(50):
        u = rng.normal(scale=3.0, size=(m, 2))
        a = a_free + gain[:, None] * u
        held = G @ u.ravel() <= h + 1e-9
        # h_max = S^2 - |v|^2 with h_max' = -2 v.a >= -rate h_max, and the same for
        # h_min = |v|^2 - s^2: the rows hold exactly when the barriers' conditions do
        vdot = np.einsum("ij,ij->i", v, a)
        upper = -2 * vdot >= -cfg.speed_rate * (cfg.speed**2 - (v**2).sum(axis=1)) - 1e-9
        lower = 2 * vdot >= -cfg.speed_rate * ((v**2).sum(axis=1) - cfg.min_speed**2) - 1e-9
        np.testing.assert_array_equal(held, np.concatenate([upper, lower]))
    # with a finite reach only the rows the box can violate are kept
    few = speed_rows(v, a_free, gain, cfg, reach=2.0)
    assert few is not None and few[0].shape[0] < 2 * m
    assert speed_rows(v, a_free, gain, SafetyConfig(), reach=np.inf) is None


@pytest.mark.parametrize("m", [10, 60, 500])
def test_pairs_within_reach_is_the_brute_force_set(m):
    from swarm_env.core.neighbours import all_pairs, pairs_within_reach

    rng = np.random.default_rng(m)
    x = rng.uniform(0.0, 3.0 * np.sqrt(m), (m, 2))
    reach = rng.exponential(0.6, m)  # a long tail: the ball queries matter
    reach[: max(1, m // 50)] *= 8.0
    i, j = pairs_within_reach(x, reach)
    ai, aj = all_pairs(m)
    d = np.linalg.norm(x[ai] - x[aj], axis=1)
    keep = d <= reach[ai] + reach[aj]
    np.testing.assert_array_equal(i, ai[keep])  # the same pairs, sorted by (i, j)
    np.testing.assert_array_equal(j, aj[keep])
    assert 0 < i.size < ai.size


def test_the_swarm_ranks_its_barriers_above_the_grip_and_speed_rows(monkeypatch):
    """The simulation gives the allocation each row's rank: the barriers between members
    1, the grip and speed rows 0 (they give way first when the box cannot meet all)."""
    from swarm_env.allocation import QPAllocator
    from swarm_env.scenarios.wmr_circle import WmrConfig, build_simulation

    seen = []
    solve = QPAllocator.solve

    def spy(self, *args, **kwargs):
        if kwargs.get("G") is not None:
            seen.append((np.asarray(kwargs["h"]).size, kwargs.get("row_priorities")))
        return solve(self, *args, **kwargs)

    monkeypatch.setattr(QPAllocator, "solve", spy)
    config = WmrConfig(num_members=30)  # sparse rows (60 forces)
    sim = build_simulation(config)
    sim.reset(*config.initial_state(np.random.default_rng(0)))
    kinds = set()
    for _ in range(30):
        before = len(seen)
        rec = sim.step()
        for rows, ranks in seen[before:]:
            assert ranks is not None and ranks.shape == (rows,)
            pairs = rec.safety_rows
            assert np.all(ranks[:pairs] == 1.0) and np.all(ranks[pairs:] == 0.0)
            kinds.add((pairs > 0, rows > pairs))
    assert (True, True) in kinds  # ticks with barriers and limits both in the rows
