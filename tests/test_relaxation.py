"""The relaxation order of the allocation: the box and the rows stay hard, B u = nu gives
way, temperature and potential before the center; each case forced on purpose."""

# (the center rows are the first two of B, the temperature and potential rows the last two)

from __future__ import annotations

import numpy as np
import pytest

from swarm_env.allocation import QPAllocator, min_feasible_bound


def assert_least_squares_under(B, nu, u, lo, hi, G=None, h=None, rtol=1e-6):
    """KKT of ``min 1/2 [u'u + sum_i g_i (B_i u - nu_i)^2]`` over the T and J rows (``g``:
    the lexicographic weights) s.t. the center rows exact, the rows ``G u <= h`` and the
    box: on the free components the gradient is a combination of the center rows and
    the held rows, the held rows' multipliers pushing the right way."""
    from swarm_env.allocation.dual import lexicographic_weights
    from swarm_env.allocation.result import default_priorities

    k = B.shape[1]
    g = lexicographic_weights(B, np.ones(k), default_priorities(B.shape[0]))[2:]
    grad = u + B[2:].T @ (g * (B[2:] @ u - nu[2:]))
    free = (u > np.broadcast_to(lo, k) + 1e-9) & (u < np.broadcast_to(hi, k) - 1e-9)
    cons = [B[:2]]
    held = np.zeros(0, dtype=bool)
    if G is not None:
        held = G @ u >= h - 1e-7
        cons.append(G[held])
    C = np.vstack(cons)[:, free]
    mult = np.linalg.lstsq(C.T, -grad[free], rcond=None)[0]
    scale = max(1.0, float(np.max(np.abs(grad))))
    assert np.max(np.abs(grad[free] + C.T @ mult), initial=0.0) <= rtol * scale
    assert np.all(mult[2:] >= -rtol * scale)  # rows u <= h push the gradient back


def _problem(seed: int, k: int = 12):
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(4, k))
    nu = rng.normal(size=4) * 3.0
    return B, nu


@pytest.mark.parametrize("seed", range(5))
def test_box_too_small_relaxes_t_and_j_before_the_center(seed):
    B, nu = _problem(seed)
    top = min_feasible_bound(B[:2], nu[:2])  # the center alone
    full = min_feasible_bound(B, nu)
    assert top < full
    bound = 0.5 * (top + full)  # the center reachable, the whole nu not
    res = QPAllocator(4, B.shape[1]).solve(B, nu, -bound, bound)
    assert res.status == "infeasible" and not res.feasible
    assert np.abs(res.u).max() <= bound + 1e-12  # the box holds
    shortfall = B @ res.u - nu
    np.testing.assert_allclose(res.shortfall, shortfall, atol=1e-12)
    assert np.abs(shortfall[:2]).max() <= 1e-6 * max(1.0, np.abs(nu).max())  # center exact
    assert np.abs(shortfall[2:]).max() > 1e-3  # T or J gave way


@pytest.mark.parametrize("seed", range(5))
def test_rows_that_conflict_with_b_u_nu_override_it_and_hold(seed):
    B, nu = _problem(seed)
    bound = 2.0 * min_feasible_bound(B, nu)  # the box alone allows B u = nu
    G = B[2:3].copy()  # a row asking the temperature row for 1 less than nu
    h = np.array([nu[2] - 1.0])
    res = QPAllocator(4, B.shape[1]).solve(B, nu, -bound, bound, G=G, h=h)
    assert res.status == "overridden"
    assert res.inequality_violation <= 1e-9 and (G @ res.u - h).max() <= 1e-8  # row holds
    assert np.abs(res.u).max() <= bound + 1e-12
    assert np.abs(res.shortfall[:2]).max() <= 1e-6  # the center exact
    # T and J in least squares under it, against the effort (lexicographic weights): the
    # KKT conditions of that problem hold, and the temperature row gives way by about
    # what the row asks
    assert_least_squares_under(B, nu, res.u, -bound, bound, G, h)
    assert res.shortfall[2] == pytest.approx(-1.0, abs=0.1)


def test_rows_the_box_cannot_meet_are_violated_by_the_least_amount():
    B, nu = _problem(7)
    bound = 2.0 * min_feasible_bound(B, nu)
    k = B.shape[1]
    G = np.zeros((1, k))
    G[0, 0] = 1.0  # u_0 <= -bound - 1: impossible within the box
    h = np.array([-bound - 1.0])
    res = QPAllocator(4, k).solve(B, nu, -bound, bound, G=G, h=h)
    assert not res.feasible
    assert np.abs(res.u).max() <= bound + 1e-12  # the box still holds
    assert res.u[0] == pytest.approx(-bound, abs=1e-6)  # as far as the box allows
    assert res.inequality_violation == pytest.approx(1.0, abs=1e-5)


def test_a_feasible_problem_is_not_relaxed():
    B, nu = _problem(3)
    bound = 1.5 * min_feasible_bound(B, nu)
    res = QPAllocator(4, B.shape[1]).solve(B, nu, -bound, bound)
    assert res.status == "optimal" and res.feasible and res.shortfall is None


def _least_excess(G, h, lo, hi, G_hard=None, h_hard=None):
    """``min t`` s.t. ``G u <= h + t``, ``G_hard u <= h_hard``, the box (HiGHS)."""
    from scipy.optimize import linprog

    r, k = G.shape
    A = np.hstack([G, -np.ones((r, 1))])
    b = h
    if G_hard is not None:
        A = np.vstack([A, np.hstack([G_hard, np.zeros((G_hard.shape[0], 1))])])
        b = np.concatenate([h, h_hard])
    bounds = list(zip(lo, hi, strict=True)) + [(0.0, None)]
    res = linprog(np.r_[np.zeros(k), 1.0], A_ub=A, b_ub=b, bounds=bounds, method="highs")
    assert res.status == 0
    return float(res.x[-1])


def test_barriers_rank_above_the_limits_when_both_cannot_hold():
    """Two rows of the box |u| <= 1 that cannot both hold: a barrier (priority 1) asking
    u0 + u1 >= 1.6 and a limit (priority 0) asking u0 + u1 <= 1. One level shares the
    conflict (each gives way by 0.3 / sqrt 2, unit-norm rows); ranked, the barrier holds
    and the limit gives way by all of it."""
    B, nu = _problem(11)
    k = B.shape[1]
    bound = 1.0
    assert min_feasible_bound(B, nu) < bound  # the box alone allows B u = nu
    G = np.zeros((2, k))
    G[0, :2] = -1.0  # -u0 - u1 <= -1.6
    G[1, :2] = 1.0  # u0 + u1 <= 1
    h = np.array([-1.6, 1.0])
    for rows in (G, __import__("scipy.sparse", fromlist=["csr_matrix"]).csr_matrix(G)):
        shared = QPAllocator(4, k).solve(B, nu, -bound, bound, G=rows, h=h)
        ranked = QPAllocator(4, k).solve(
            B, nu, -bound, bound, G=rows, h=h, row_priorities=[1.0, 0.0]
        )
        for res in (shared, ranked):
            assert res.status == "overridden" and np.abs(res.u).max() <= bound + 1e-12
        s = shared.u[0] + shared.u[1]
        assert s == pytest.approx(1.3, abs=1e-5)  # the least largest excess, shared
        r = ranked.u[0] + ranked.u[1]
        assert r >= 1.6 - 1e-7  # the barrier holds
        assert r == pytest.approx(1.6, abs=1e-5)  # the limit gives way by no more
        assert ranked.inequality_violation == pytest.approx(0.6 / np.sqrt(2), abs=1e-5)


@pytest.mark.parametrize("seed", range(8))
def test_ranked_rows_give_way_level_by_level(seed):
    """Random barriers and limits that the box cannot meet together, each row on 2-4
    forces as the swarm's (a member's grip and speed rows on its own two forces, a
    pair's barrier on four): the barriers give way by the least the box allows whatever
    the limits do (the LP's least excess of the barriers alone), and the limits by the
    least that leaves the barriers there."""
    rng = np.random.default_rng(100 + seed)
    k = 16
    lo, hi = -np.ones(k), np.ones(k)
    while True:  # a draw whose rows conflict in the box (most do)
        B = rng.normal(size=(4, k))
        nu = rng.normal(size=4) * 0.3
        G = np.zeros((12, k))
        for i, nnz in enumerate([4] * 6 + [2] * 6):
            G[i, rng.choice(k, nnz, replace=False)] = rng.normal(size=nnz)
        G /= np.linalg.norm(G, axis=1)[:, None]
        h = -np.abs(G).sum(axis=1) * rng.uniform(0.2, 0.8, 12)  # each alone within the box
        if _least_excess(G, h, lo, hi) > 1e-3:
            break
    pri = np.r_[np.ones(6), np.zeros(6)]
    high, low = pri > 0, pri == 0
    t_high = _least_excess(G[high], h[high], lo, hi)
    res = QPAllocator(4, k).solve(B, nu, lo, hi, G=G, h=h, row_priorities=pri)
    assert np.all(np.abs(res.u) <= 1.0 + 1e-12)
    excess = np.maximum(G @ res.u - h, 0.0)
    # the barriers first: within a percent of their least excess (the tau weight is finite)
    assert t_high - 1e-7 <= excess[high].max() <= 1.01 * t_high + 1e-7
    # then the limits, with the barriers held at (about) that excess
    t_low = _least_excess(G[low], h[low], lo, hi, G[high], h[high] + excess[high] + 1e-9)
    assert excess[low].max() <= 1.01 * t_low + 1e-6
    # one level lets a barrier give way by more (the conflict is shared), or the same
    shared = QPAllocator(4, k).solve(B, nu, lo, hi, G=G, h=h)
    assert np.maximum(G[high] @ shared.u - h[high], 0.0).max() >= excess[high].max() - 1e-7


def test_row_priorities_are_checked():
    B, nu = _problem(2)
    k = B.shape[1]
    G, h = np.eye(k)[:2], np.ones(2)
    qp = QPAllocator(4, k)
    from swarm_env.errors import InvalidValueError

    with pytest.raises(InvalidValueError, match="row_priorities.*one priority per row"):
        qp.solve(B, nu, -5.0, 5.0, G=G, h=h, row_priorities=[1.0])
    with pytest.raises(InvalidValueError, match="row_priorities must be finite"):
        qp.solve(B, nu, -5.0, 5.0, G=G, h=h, row_priorities=[1.0, np.nan])
    with pytest.raises(InvalidValueError, match="row_priorities must be a real array"):
        qp.solve(B, nu, -5.0, 5.0, G=G, h=h, row_priorities=[1.0 + 1j, 0.0])


def _conflict(seed: int, kinds=(4,) * 6 + (2,) * 6):
    """Random rows on 2-4 of 16 forces that cannot all hold in the box |u| <= 1."""
    rng = np.random.default_rng(seed)
    k = 16
    lo, hi = -np.ones(k), np.ones(k)
    while True:
        B = rng.normal(size=(4, k))
        nu = rng.normal(size=4) * 0.3
        G = np.zeros((len(kinds), k))
        for i, nnz in enumerate(kinds):
            G[i, rng.choice(k, nnz, replace=False)] = rng.normal(size=nnz)
        G /= np.linalg.norm(G, axis=1)[:, None]
        h = -np.abs(G).sum(axis=1) * rng.uniform(0.2, 0.8, len(kinds))
        if _least_excess(G, h, lo, hi) > 1e-3:
            return B, nu, G, h, lo, hi


@pytest.mark.parametrize("seed", range(4))
def test_three_levels_give_way_top_down_with_sparse_rows(seed):
    """Three levels of sparse rows: each level's largest excess is within a percent of
    the LP's least with every row above held at the excess it gave way by."""
    import scipy.sparse as sp

    B, nu, G, h, lo, hi = _conflict(300 + seed)
    pri = np.r_[np.full(4, 2.0), np.ones(4), np.zeros(4)]
    res = QPAllocator(4, 16).solve(B, nu, lo, hi, G=sp.csr_matrix(G), h=h, row_priorities=pri)
    assert np.all(np.abs(res.u) <= 1.0 + 1e-12) and np.isfinite(res.u).all()
    excess = np.maximum(G @ res.u - h, 0.0)
    shared = QPAllocator(4, 16).solve(B, nu, lo, hi, G=G, h=h)
    top = pri == 2.0
    t_top = _least_excess(G[top], h[top], lo, hi)
    assert t_top - 1e-7 <= excess[top].max() <= 1.01 * t_top + 1e-6
    assert excess[top].max() <= np.maximum(G[top] @ shared.u - h[top], 0.0).max() + 1e-7
    for level in (1.0, 0.0):
        at, above = pri == level, pri > level
        t = _least_excess(G[at], h[at], lo, hi, G[above], h[above] + excess[above] + 1e-9)
        assert excess[at].max() <= 1.01 * t + 1e-6


def test_a_ranked_solve_that_stalls_says_so(monkeypatch):
    """When the interior-point method stops at its iteration limit on a ranked level, the
    answer is still bounded and kept if it ranks better, and its status says the solver
    was inaccurate instead of claiming a converged relaxation."""
    import swarm_env.allocation.fallback as fallback
    from swarm_env.allocation.elastic import ElasticSolution

    # a conflict whose ranked solve converges (on about a third of these draws a level
    # with hard rows stops at PIQP's iteration limit by itself, and says so)
    B, nu, G, h, lo, hi = _conflict(102)
    pri = np.r_[np.ones(6), np.zeros(6)]
    honest = QPAllocator(4, 16).solve(B, nu, lo, hi, G=G, h=h, row_priorities=pri)
    solve = fallback.elastic_solve

    def stalled(*args, **kwargs):
        sol = solve(*args, **kwargs)
        if kwargs.get("hard") is None:
            return sol
        return ElasticSolution(sol.u, sol.row_excess, sol.top_exact, "PIQP_MAX_ITER_REACHED", 200)

    monkeypatch.setattr(fallback, "elastic_solve", stalled)
    res = QPAllocator(4, 16).solve(B, nu, lo, hi, G=G, h=h, row_priorities=pri)
    np.testing.assert_array_equal(res.u, honest.u)  # the same forces ...
    assert honest.status == "overridden" and res.status == "solver_inaccurate"  # ... said so
