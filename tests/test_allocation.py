"""Property tests of swarm_env.allocation (pinv, QP allocator, minimum feasible bound)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import linprog

import swarm_env.allocation as alloc_mod
from benchmarks.allocation import _effectiveness, bench_allocation, format_table
from swarm_env.allocation import (
    STATUSES,
    AllocationResult,
    QPAllocator,
    allocate,
    min_feasible_allocation,
    min_feasible_bound,
)
from swarm_env.allocation.problem import TOLERANCES, AllocationProblem, Tolerances

N = 2  # planar swarm: m = n + 2 = 4 rows


# --------------------------------------------------------------------------- helpers


def _swarm_B(
    rng: np.random.Generator,
    M: int,
    *,
    equal_v: bool = False,
    equal_x: bool = False,
    at_rest: bool = False,
) -> np.ndarray:
    """Effectiveness matrix from the model formulas, written member by member.

    ``equal_v`` gives all members the same velocity and ``wtil = wbar`` (then the
    temperature row vanishes); ``equal_x`` puts every member at the centre (potential
    row vanishes); ``at_rest`` sets all velocities to zero.
    """
    g = rng.uniform(0.5, 2.0, M)
    wbar = rng.uniform(0.5, 2.0, M)
    wtil = wbar.copy() if equal_v else rng.uniform(0.5, 2.0, M)
    alpha = rng.uniform(0.5, 2.0, M)
    x = rng.normal(size=(M, N))
    v = rng.normal(size=(M, N))
    if equal_v:
        v[:] = v[0]
    if at_rest:
        v[:] = 0.0
    if equal_x:
        x[:] = x[0]
    Wbar, Wtil = wbar.sum(), wtil.sum()
    xbar = sum(wbar[i] * x[i] for i in range(M)) / Wbar
    vbar = sum(wbar[i] * v[i] for i in range(M)) / Wbar
    chi = sum(alpha[j] * (x[j] - xbar) for j in range(M)) / Wbar
    B = np.zeros((N + 2, N * M))
    for i in range(M):
        cols = slice(N * i, N * (i + 1))
        B[:N, cols] = (wbar[i] / Wbar) * g[i] * np.eye(N)
        B[N, cols] = (g[i] / M) * (wtil[i] * v[i] - (Wtil / Wbar) * wbar[i] * vbar)
        B[N + 1, cols] = g[i] * (alpha[i] * (x[i] - xbar) - wbar[i] * chi)
    return B


def _problem(seed: int, M: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    M = int(rng.integers(2, 30)) if M is None else M
    return _swarm_B(rng, M), rng.normal(size=N + 2)


def _assert_qp_kkt(
    B: np.ndarray,
    nu: np.ndarray,
    u: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    w: np.ndarray,
    tol: float = 1e-6,
) -> None:
    """KKT of min 1/2 u'Wu s.t. Bu = nu, lo <= u <= hi, checked independently."""
    assert np.max(np.abs(B @ u - nu)) <= tol
    assert np.all(u >= lo) and np.all(u <= hi)
    scale = float(np.max(np.abs(u)))
    at_hi = u >= hi - 1e-9 * scale
    at_lo = (u <= lo + 1e-9 * scale) & ~at_hi
    free = ~(at_hi | at_lo)
    # Stationarity on the free inputs determines the equality multipliers.
    lam, *_ = np.linalg.lstsq(B[:, free].T, w[free] * u[free], rcond=None)
    g = B.T @ lam - w * u  # bound multipliers: >= 0 at upper, <= 0 at lower
    gs = float(np.max(np.abs(w * u)))
    assert np.max(np.abs(g[free]), initial=0.0) <= 1e-6 * gs
    assert np.all(g[at_hi] >= -1e-6 * gs)
    assert np.all(g[at_lo] <= 1e-6 * gs)


def _lp_feasible(B: np.ndarray, nu: np.ndarray, b: float) -> bool:
    """Brute feasibility of {B u = nu, |u| <= b} with HiGHS defaults."""
    k = B.shape[1]
    res = linprog(np.zeros(k), A_eq=B, b_eq=nu, bounds=[(-b, b)] * k, method="highs")
    return res.status == 0


# --------------------------------------------------------------------------- model helper


def test_bench_helper_matches_formulas() -> None:
    rng = np.random.default_rng(3)
    M = 7
    g, wbar, wtil, alpha = (rng.uniform(0.5, 2.0, M) for _ in range(4))
    x, v = rng.normal(size=(M, N)), rng.normal(size=(M, N))
    B = _effectiveness(x, v, g, wbar, wtil, alpha)
    # Same numbers through the member-by-member helper (same draw order).
    rng2 = np.random.default_rng(3)
    assert np.allclose(B, _swarm_B(rng2, M), atol=1e-14)
    # The centre rows are the weighted-mean operator: B_c u = sum wbar_i g_i u_i / Wbar.
    u = rng.normal(size=N * M)
    expect = (wbar * g) @ u.reshape(M, N) / wbar.sum()
    assert np.allclose(B[:N] @ u, expect)


# --------------------------------------------------------------------------- pinv


@pytest.mark.parametrize("seed", range(6))
def test_pinv_is_weighted_minimum_norm(seed: int) -> None:
    B, nu = _problem(seed)
    k = B.shape[1]
    w = np.random.default_rng(seed + 100).uniform(0.2, 5.0, k)
    res = allocate(B, nu, weights=w, method="pinv")
    assert res.status == "unconstrained" and res.feasible and res.method == "pinv"
    assert res.residual <= 1e-10
    # u lies in the range of W^-1 B' (the optimality condition of min u'Wu, Bu = nu) ...
    lam, *_ = np.linalg.lstsq((B / w).T, res.u, rcond=None)
    assert np.allclose((B / w).T @ lam, res.u, atol=1e-10)
    # ... and equals the textbook formula.
    expect = (B / w).T @ np.linalg.solve((B / w) @ B.T, nu)
    assert np.allclose(res.u, expect, atol=1e-9)
    # Any other solution of B u = nu costs more: add a null-space direction.
    null = np.linalg.svd(B)[2][-1]
    assert (res.u + 0.1 * null) @ (w * (res.u + 0.1 * null)) > res.u @ (w * res.u)


@pytest.mark.parametrize(("kind", "row"), [("equal_v", N), ("at_rest", N), ("equal_x", N + 1)])
def test_pinv_rank_deficient(kind: str, row: int) -> None:
    rng = np.random.default_rng(11)
    B = _swarm_B(rng, 8, **{kind: True})
    assert np.max(np.abs(B[row])) <= 1e-12  # the row really vanished
    nu = rng.normal(size=N + 2)
    res = allocate(B, nu, method="pinv")
    assert res.status == "rank_deficient"
    assert np.isfinite(res.u).all()
    others = np.arange(N + 2) != row
    # The reachable rows hold exactly, the lost row keeps its whole demand.
    assert np.max(np.abs(B[others] @ res.u - nu[others])) <= 1e-9
    assert res.residual == pytest.approx(abs(nu[row]), rel=1e-9)
    assert not res.feasible
    # nu inside the reduced range: still exact and feasible.
    nu[row] = 0.0
    res2 = allocate(B, nu, method="pinv")
    assert res2.status == "rank_deficient" and res2.feasible and res2.residual <= 1e-9


def test_pinv_zero_matrix_gives_zero() -> None:
    res = allocate(np.zeros((4, 6)), np.ones(4), method="pinv")
    assert np.array_equal(res.u, np.zeros(6)) and res.status == "rank_deficient"


# --------------------------------------------------------------------------- qp vs pinv


@pytest.mark.parametrize("seed", range(5))
def test_qp_with_inactive_bounds_equals_pinv(seed: int) -> None:
    B, nu = _problem(seed)
    k = B.shape[1]
    w = np.random.default_rng(seed).uniform(0.5, 3.0, k) if seed % 2 else None
    ref = allocate(B, nu, weights=w, method="pinv")
    peak = float(np.max(np.abs(ref.u)))
    res = allocate(B, nu, lower=-2 * peak, upper=2 * peak, weights=w, method="qp")
    assert res.status == "optimal" and res.method == "pinv"  # fast path
    assert np.allclose(res.u, ref.u, atol=1e-6)
    # Same through OSQP itself (bypassing the fast path) and without any bounds.
    qp = QPAllocator(B.shape[0], k, weights=w)
    lo, hi = np.full(k, -2 * peak), np.full(k, 2 * peak)
    osqp_res = qp._solve_bounded(AllocationProblem(B, nu, lo, hi, 1e-6, start=ref.u))
    assert osqp_res.method == "osqp" and osqp_res.status == "optimal"
    assert np.allclose(osqp_res.u, ref.u, atol=1e-6)
    free = allocate(B, nu, weights=w, method="qp")
    assert free.status == "unconstrained" and np.allclose(free.u, ref.u, atol=1e-12)


# --------------------------------------------------------------------------- bounds


def test_bounds_always_hold_and_no_nan() -> None:
    rng = np.random.default_rng(2024)
    statuses = set()
    for trial in range(120):
        M = int(rng.integers(1, 25))
        B = _swarm_B(rng, M, equal_x=trial % 17 == 0, at_rest=trial % 13 == 0)
        k = B.shape[1]
        nu = rng.normal(size=N + 2) * rng.choice([0.1, 1.0, 10.0])
        kind = trial % 4
        if kind == 0:  # symmetric scalar bound, anywhere from tiny to loose
            hi = rng.uniform(0.01, 3.0)
            lo = -hi
        elif kind == 1:  # asymmetric per-input bounds
            lo = -rng.uniform(0.0, 2.0, k)
            hi = rng.uniform(0.0, 2.0, k)
        elif kind == 2:  # one-sided
            lo, hi = rng.uniform(-1.0, 0.0, k), np.inf
        else:  # box not containing zero, some inputs fixed
            lo = rng.uniform(0.1, 0.5, k)
            hi = lo + rng.uniform(0.0, 1.0, k) * (rng.random(k) > 0.3)
        res = allocate(B, nu, lower=lo, upper=hi)
        statuses.add(res.status)
        assert res.status in STATUSES
        assert res.u.shape == (k,) and np.isfinite(res.u).all()
        assert np.all(res.u >= np.broadcast_to(lo, k)) and np.all(res.u <= np.broadcast_to(hi, k))
        assert res.residual == pytest.approx(np.max(np.abs(B @ res.u - nu)), abs=1e-15)
        assert res.feasible == (res.residual <= 1e-6 * max(1.0, np.max(np.abs(nu))))
        if res.status == "infeasible":
            assert not res.feasible
        if res.status == "optimal":
            assert res.feasible
    assert {"optimal", "infeasible"} <= statuses


@pytest.mark.parametrize("seed", range(12))
def test_status_matches_min_feasible_bound(seed: int) -> None:
    B, nu = _problem(seed, M=[3, 6, 20, 60][seed % 4])
    t = min_feasible_bound(B, nu)
    assert 0 < t < np.inf
    qp = QPAllocator(*B.shape)
    k = B.shape[1]
    for factor in (1 + 1e-6, 1 + 1e-3, 1.05, 1.5):
        b = t * factor + 1e-12
        res = qp.solve(B, nu, -b, b)
        assert res.status == "optimal" and res.feasible, (factor, res.status)
        assert res.residual <= 1e-6 and np.max(np.abs(res.u)) <= b
        _assert_qp_kkt(B, nu, res.u, np.full(k, -b), np.full(k, b), np.ones(k))
    for factor in (1 - 1e-3, 0.9, 0.5, 0.0):
        b = t * factor
        res = qp.solve(B, nu, -b, b)
        assert res.status == "infeasible" and not res.feasible, (factor, res.status)
        assert res.residual > 1e-6 and np.max(np.abs(res.u)) <= b


@pytest.mark.parametrize("seed", [54, 105, 221])
def test_near_boundary_answer_is_exact_optimum(seed: int) -> None:
    # Draws where OSQP reports "solved" just above the minimum bound but polishing
    # fails, leaving u ~1e-5 off the optimum: the answer must still satisfy KKT.
    rng = np.random.default_rng(seed)
    M = int(rng.choice([1, 2, 3, 6, 10, 20, 50, 100]))
    B = _swarm_B(rng, M)
    nu = rng.normal(size=N + 2) * rng.choice([0.01, 1.0, 100.0])
    k = B.shape[1]
    w = rng.uniform(0.2, 5.0, k) if seed % 3 == 0 else np.ones(k)
    b = min_feasible_bound(B, nu) * (1 + 1e-6) + 1e-12
    res = QPAllocator(*B.shape, weights=w).solve(B, nu, -b, b)
    assert res.status == "optimal"
    _assert_qp_kkt(B, nu, res.u, np.full(k, -b), np.full(k, b), w)


@pytest.mark.parametrize("seed", range(4))
def test_status_when_alternating_infeasible_and_feasible(seed: int) -> None:
    # One allocator across regimes: a kept infeasibility proof must never leak into a
    # later feasible call, and a feasible call must not hide a later infeasible one.
    B, nu = _problem(seed + 60, M=[5, 15][seed % 2])
    t = min_feasible_bound(B, nu)
    qp = QPAllocator(*B.shape)
    factors = [0.5, 1.5, 0.9, 1 + 1e-6, 1 - 1e-3, 1.01, 0.2, 1 + 1e-3, 0.999, 3.0]
    for factor in factors:
        b = t * factor + (1e-12 if factor > 1 else 0.0)
        res = qp.solve(B, nu, -b, b)
        expected = "optimal" if factor > 1 else "infeasible"
        assert res.status == expected, (factor, res.status)


@pytest.mark.parametrize("seed", range(6))
def test_min_feasible_bound_is_tight(seed: int) -> None:
    B, nu = _problem(seed + 40, M=[4, 10, 50][seed % 3])
    t, u_star = min_feasible_allocation(B, nu)
    assert u_star is not None
    assert np.max(np.abs(u_star)) == pytest.approx(t, rel=1e-9)
    assert np.max(np.abs(B @ u_star - nu)) <= 1e-8
    # Brute check with an independent feasibility LP.
    assert _lp_feasible(B, nu, t * (1 + 1e-7))
    assert not _lp_feasible(B, nu, 0.99 * t)
    # The QP at exactly that bound is feasible and has to use all of it.
    res = QPAllocator(*B.shape).solve(B, nu, -t, t)
    assert res.feasible and res.residual <= 1e-6
    assert np.max(np.abs(res.u)) == pytest.approx(t, rel=1e-6)
    assert min_feasible_bound(B, nu) == t


def test_min_feasible_bound_edge_cases() -> None:
    rng = np.random.default_rng(5)
    B = _swarm_B(rng, 5, equal_x=True)  # potential row is zero
    nu = rng.normal(size=N + 2)
    assert min_feasible_bound(B, np.zeros(N + 2)) == 0.0
    assert min_feasible_allocation(B, np.zeros(N + 2))[1] is not None
    assert min_feasible_bound(B, nu) == np.inf  # nu_J != 0 is unreachable
    assert min_feasible_allocation(B, nu)[1] is None
    nu[N + 1] = 0.0
    t = min_feasible_bound(B, nu)
    assert 0 < t < np.inf
    res = allocate(B, nu, lower=-t * 1.001, upper=t * 1.001)
    assert res.status == "optimal" and res.residual <= 1e-6
    with pytest.raises(ValueError, match="nu"):
        min_feasible_bound(B, np.ones(3))


# --------------------------------------------------------------------------- optimality


@pytest.mark.parametrize("seed", range(8))
def test_qp_active_bounds_satisfy_kkt(seed: int) -> None:
    B, nu = _problem(seed + 7)
    k = B.shape[1]
    w = np.random.default_rng(seed).uniform(0.3, 3.0, k) if seed % 2 else np.ones(k)
    t = min_feasible_bound(B, nu)
    peak = float(np.max(np.abs(allocate(B, nu, weights=w, method="pinv").u)))
    b = t + 0.4 * (peak - t)
    res = allocate(B, nu, lower=-b, upper=b, weights=w)
    assert res.status == "optimal"
    assert np.max(np.abs(res.u)) == pytest.approx(b)  # some bound is active
    _assert_qp_kkt(B, nu, res.u, np.full(k, -b), np.full(k, b), w)


def test_iteration_limit_falls_back_to_exact_solution() -> None:
    B, nu = _problem(1, M=15)
    k = B.shape[1]
    t = min_feasible_bound(B, nu)
    b = 1.2 * t
    res = QPAllocator(*B.shape, max_iter=1, dual=False).solve(B, nu, -b, b)
    assert res.status == "optimal" and res.method == "active_set"
    _assert_qp_kkt(B, nu, res.u, np.full(k, -b), np.full(k, b), np.ones(k))
    ref = QPAllocator(*B.shape).solve(B, nu, -b, b)
    assert np.allclose(res.u, ref.u, atol=1e-6)


def test_non_finite_osqp_output_is_guarded(monkeypatch: pytest.MonkeyPatch) -> None:
    B, nu = _problem(2, M=10)
    k = B.shape[1]
    b = 1.3 * min_feasible_bound(B, nu)
    good = QPAllocator(*B.shape).solve(B, nu, -b, b)

    def broken(self: object) -> tuple[int, int, bool, np.ndarray]:
        return 1, 7, True, np.full(k, np.nan)

    monkeypatch.setattr(alloc_mod.OsqpProblem, "solve", broken)
    res = QPAllocator(*B.shape, dual=False).solve(B, nu, -b, b)
    assert np.isfinite(res.u).all() and res.status == "optimal"
    assert np.allclose(res.u, good.u, atol=1e-6)


def test_public_osqp_api_path_gives_same_answers() -> None:
    # _Osqp talks to the compiled solver directly when it can; the public-API branch
    # (other osqp versions) must behave the same.
    B, nu = _problem(12, M=9)
    t = min_feasible_bound(B, nu)
    fast, public = QPAllocator(*B.shape, dual=False), QPAllocator(*B.shape, dual=False)
    public.solve(B, nu, -1.3 * t, 1.3 * t)
    main_problem = public._problems.get(0)  # the OSQP problem without row slots
    assert main_problem is not None
    main_problem.raw = None
    for factor in (1.3, 1.1, 0.7, 1.2):
        b = factor * t
        a, c = fast.solve(B, nu, -b, b), public.solve(B, nu, -b, b)
        assert a.status == c.status and np.allclose(a.u, c.u, atol=1e-6)


def test_asymmetric_and_fixed_bounds() -> None:
    B, nu = _problem(9, M=12)
    k = B.shape[1]
    rng = np.random.default_rng(9)
    t = min_feasible_bound(B, nu)
    for c in (1.2, 1.5):
        lo = -rng.uniform(0.7, 1.3, k) * c * t
        hi = rng.uniform(0.7, 1.3, k) * c * t
        lo[:2] = hi[:2] = 0.1 * t  # two inputs pinned
        res = allocate(B, nu, lower=lo, upper=hi)
        assert res.status == "optimal"
        if c == 1.2:  # tight enough that bounds other than the pinned ones are active
            assert np.sum((res.u <= lo) | (res.u >= hi)) > 2
        assert np.all(res.u[:2] == 0.1 * t)
        _assert_qp_kkt(B, nu, res.u, lo, hi, np.ones(k))


# --------------------------------------------------------------------------- infeasible


def test_infeasible_fallback_prefers_the_centre() -> None:
    rng = np.random.default_rng(21)
    B = _swarm_B(rng, 10)
    nu = np.array([3.0, -2.0, 0.5, -0.5])  # demanding centre acceleration
    b = 0.5 * min_feasible_bound(B, nu)

    def shares(priorities: np.ndarray | None) -> tuple[float, float, AllocationResult]:
        res = QPAllocator(*B.shape, priorities=priorities).solve(B, nu, -b, b)
        r = np.abs(B @ res.u - nu)
        return float(np.max(r[:N])), float(np.max(r[N:])), res

    centre, shape, res = shares(None)  # default: centre 10, T 1, J 1
    assert res.status == "infeasible" and res.method == "wls"
    assert np.max(np.abs(res.u)) <= b
    # Monotone in the priorities: equal weights, then reversed, shift the error from T
    # and J to the centre; reversed, T and J are nearly met and the centre takes it.
    centre_eq, shape_eq, _ = shares(np.ones(N + 2))
    centre_rev, shape_rev, _ = shares(np.array([1.0, 1.0, 10.0, 10.0]))
    assert centre <= centre_eq <= centre_rev
    assert shape >= shape_eq >= shape_rev
    assert shape_rev < 0.1 * centre_rev


def test_fallback_is_weighted_least_squares_optimum() -> None:
    from swarm_env.allocation.dual import lexicographic_weights

    for seed, factor in ((33, 0.6), (34, 0.3), (35, 0.15)):
        B, nu = _problem(seed, M=8)
        b = factor * min_feasible_bound(B, nu)
        qp = QPAllocator(*B.shape)
        res = qp.solve(B, nu, -b, b)
        assert res.status == "infeasible"
        at_hi, at_lo = res.u >= b - 1e-12, res.u <= -b + 1e-12
        free = ~(at_hi | at_lo)
        if min_feasible_bound(B[:-2], nu[:-2]) <= b:
            # the centre within reach: exact, and T and J in least squares under it,
            # KKT of min 1/2[u'u + sum_i g_i (B_i u - nu_i)^2] s.t. B_c u = nu_c on the
            # box, g_i the lexicographic weights of the T and J rows
            assert np.abs(res.shortfall[:-2]).max() <= 1e-6 * max(1.0, np.abs(nu).max())
            g = lexicographic_weights(B, np.ones(B.shape[1]))[-2:]
            base = res.u + B[-2:].T @ (g * (B[-2:] @ res.u - nu[-2:]))
            lam = np.linalg.lstsq(B[:-2, free].T, base[free], rcond=None)[0]
            grad = base - B[:-2].T @ lam
            scale = max(1.0, float(np.max(np.abs(base))))
        else:
            # KKT of min 1/2[(Bu-nu)'V(Bu-nu) + u'u] on the box, V = gamma * priorities^2.
            v = qp.gamma * qp.priorities**2
            grad = res.u + B.T @ (v * (B @ res.u - nu))
            scale = np.max(np.abs(B.T @ (v * nu)))
        assert np.max(np.abs(grad[free]), initial=0.0) <= 1e-6 * scale
        assert np.all(grad[at_hi] <= 1e-6 * scale) and np.all(grad[at_lo] >= -1e-6 * scale)


def test_rank_deficient_with_bounds() -> None:
    rng = np.random.default_rng(8)
    B = _swarm_B(rng, 6, at_rest=True)  # temperature row is zero
    nu = rng.normal(size=N + 2)
    res = allocate(B, nu, lower=-5.0, upper=5.0)
    assert res.status == "infeasible" and np.all(np.abs(res.u) <= 5.0)
    # The unreachable row keeps its demand; the others are met (bounds are loose): the
    # centre exactly, the potential in least squares under it against the effort, i.e.
    # min 1/2 [u'u + g (b u - nu_J)^2] s.t. C u = nu_C (g its lexicographic weight), whose
    # KKT system is linear while no bound is active.
    from swarm_env.allocation.dual import lexicographic_weights

    assert abs((B @ res.u - nu)[N]) == pytest.approx(abs(nu[N]))
    others = np.delete(B @ res.u - nu, N)
    assert np.max(np.abs(others[:N])) <= 1e-6
    C, b, k = B[:N], B[N + 1], B.shape[1]
    g = lexicographic_weights(B, np.ones(k))[N + 1]
    kkt = np.block([[np.eye(k) + g * np.outer(b, b), C.T], [C, np.zeros((N, N))]])
    expected = np.linalg.solve(kkt, np.concatenate([g * b * nu[N + 1], nu[:N]]))[:k]
    assert np.abs(expected).max() < 5.0  # no bound active: the closed form applies
    np.testing.assert_allclose(res.u, expected, atol=1e-8)
    nu[N] = 0.0
    t = min_feasible_bound(B, nu)
    res = allocate(B, nu, lower=-1.01 * t, upper=1.01 * t)
    assert res.status == "optimal" and res.residual <= 1e-6
    _assert_qp_kkt(B, nu, res.u, np.full(12, -1.01 * t), np.full(12, 1.01 * t), np.ones(12))


def test_zero_box_is_infeasible_and_returns_zero() -> None:
    B, nu = _problem(4, M=5)
    res = allocate(B, nu, lower=0.0, upper=0.0)
    assert res.status == "infeasible" and np.array_equal(res.u, np.zeros(B.shape[1]))


# --------------------------------------------------------------------------- warm start


def test_warm_started_solves_agree_with_cold() -> None:
    rng = np.random.default_rng(77)
    M = 12
    g, wbar, wtil, alpha = (rng.uniform(0.5, 2.0, M) for _ in range(4))
    x, v = rng.normal(size=(M, N)), rng.normal(size=(M, N))
    nu0 = rng.normal(size=N + 2)
    B0 = _effectiveness(x, v, g, wbar, wtil, alpha)
    t0 = min_feasible_bound(B0, nu0)
    bounds = {"active": 1.3 * t0, "infeasible": 0.6 * t0}
    warm = {key: QPAllocator(N + 2, N * M) for key in bounds}
    seen = set()
    for _ in range(40):
        B = _effectiveness(x, v, g, wbar, wtil, alpha)
        nu = nu0 + 0.02 * rng.normal(size=N + 2)
        for key, b in bounds.items():
            hot = warm[key].solve(B, nu, -b, b)
            cold = QPAllocator(N + 2, N * M).solve(B, nu, -b, b)
            seen.add(hot.status)
            assert hot.status == cold.status
            assert np.allclose(hot.u, cold.u, atol=1e-6)
        x = x + 0.01 * v
        v = v + 0.01 * rng.normal(size=(M, N))
    assert {"optimal", "infeasible"} <= seen


# --------------------------------------------------------------------------- validation


def _good() -> tuple[np.ndarray, np.ndarray]:
    return _problem(0, M=3)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"B": np.ones(12)}, "B"),
        ({"B": np.ones((4, 6, 1))}, "B"),
        ({"B": np.full((4, 6), np.nan)}, "B"),
        ({"nu": np.ones(3)}, r"nu must have shape \(m,\) = \(4,\)"),
        ({"nu": np.array([1.0, np.inf, 0.0, 0.0])}, "nu"),
        ({"lower": 1.0, "upper": -1.0}, "lower must be <= upper"),
        ({"lower": np.full(6, np.nan)}, "lower"),
        ({"lower": np.ones(5)}, r"lower must be a scalar or an array of shape \(k,\) = \(6,\)"),
        ({"upper": -np.inf}, "upper"),
        ({"lower": np.inf}, "lower"),
        ({"method": "lsq"}, r"method must be one of \('qp', 'pinv'\)"),
        ({"weights": -np.ones(6)}, "weights must be strictly positive"),
        ({"weights": np.zeros(6)}, "weights"),
        ({"weights": np.ones(5)}, r"weights must have shape \(k,\) = \(6,\)"),
        ({"method": "pinv", "upper": 1.0}, "method='pinv'"),
    ],
)
def test_bad_inputs_raise(kwargs: dict, match: str) -> None:
    B, nu = _good()
    args = {"B": B, "nu": nu}
    args.update({key: kwargs.pop(key) for key in ("B", "nu") if key in kwargs})
    with pytest.raises(ValueError, match=match):
        allocate(args["B"], args["nu"], **kwargs)


def test_allocator_validation() -> None:
    B, nu = _good()
    qp = QPAllocator(4, 6)
    with pytest.raises(ValueError, match=r"B must have shape .* \(4, 6\); got shape \(4, 8\)"):
        qp.solve(np.ones((4, 8)), nu)
    with pytest.raises(ValueError, match="nu"):
        qp.solve(B, np.ones(5), -1.0, 1.0)
    with pytest.raises(ValueError, match="lower must be <= upper"):
        qp.solve(B, nu, np.zeros(6), -np.ones(6))
    with pytest.raises(ValueError, match="num_inputs"):
        QPAllocator(4, 0)
    with pytest.raises(ValueError, match="priorities"):
        QPAllocator(4, 6, priorities=[1.0, 1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match="weights"):
        QPAllocator(4, 6, weights=[1.0] * 6 + [2.0])
    with pytest.raises(ValueError, match="eps"):
        QPAllocator(4, 6, eps=0.0)


def test_result_is_frozen() -> None:
    B, nu = _good()
    res = allocate(B, nu)
    assert isinstance(res, AllocationResult)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.status = "optimal"  # type: ignore[misc]
    assert isinstance(res.iterations, int) and isinstance(res.residual, float)


# --------------------------------------------------------------------------- bench


def test_bench_smoke() -> None:
    rows = bench_allocation(sizes=(3,), repeats=4, lp_repeats=2, cold_repeats=2)
    assert len(rows) == 1 and rows[0]["M"] == 3 and rows[0]["k"] == 6
    for key in ("pinv_us", "qp_active_us", "qp_cold_us", "lp_us", "ratio_active"):
        assert rows[0][key] > 0
    table = format_table(rows)
    assert "pinv" in table and "act/pinv" in table and table.count("\n") >= 3


# --------------------------------------------------------------------------- inequality rows


def _assert_rows_kkt(B, nu, u, lo, hi, G, h, w) -> None:
    """KKT of min 1/2 u'Wu s.t. Bu = nu, box, G u <= h, with multipliers found by NNLS."""
    from scipy.optimize import lsq_linear

    assert np.max(np.abs(B @ u - nu)) <= 1e-6
    assert np.all(u >= lo) and np.all(u <= hi)
    gn = np.linalg.norm(G, axis=1)
    Gn, hn = G / gn[:, None], h / gn
    assert np.all(Gn @ u <= hn + 1e-8)
    scale = max(1.0, float(np.max(np.abs(u))))
    at_hi = u >= hi - 1e-9 * scale
    at_lo = (u <= lo + 1e-9 * scale) & ~at_hi
    active = Gn @ u >= hn - 1e-7
    free = ~(at_hi | at_lo)
    m, a = B.shape[0], int(active.sum())
    # W_F u_F = B_F' lam - G_AF' mu with mu >= 0 (lam free)
    A = np.hstack([B[:, free].T, -Gn[active][:, free].T])
    lower = np.r_[np.full(m, -np.inf), np.zeros(a)]
    sol = lsq_linear(A, (w * u)[free], bounds=(lower, np.full(m + a, np.inf)), method="bvls")
    gs = max(1.0, float(np.max(np.abs(w * u))))
    assert np.max(np.abs(A @ sol.x - (w * u)[free]), initial=0.0) <= 1e-6 * gs
    lam, mu = sol.x[:m], sol.x[m:]
    g = B.T @ lam - Gn[active].T @ mu - w * u
    assert np.all(g[at_hi] >= -1e-6 * gs) and np.all(g[at_lo] <= 1e-6 * gs)


def _rows_problem(rng: np.random.Generator, M: int, r: int):
    B = _swarm_B(rng, M)
    k = B.shape[1]
    nu = rng.normal(size=N + 2)
    G = rng.normal(size=(r, k)) * (rng.random((r, k)) < 0.4)
    G[np.abs(G).sum(axis=1) == 0, 0] = 1.0
    u_p = allocate(B, nu, method="pinv").u
    # some rows violated by the pinv answer, some not
    h = G @ u_p - rng.uniform(-0.5, 1.0, r) * np.abs(G @ u_p).max()
    return B, nu, G, h


def test_rows_answers_are_optimal_or_say_why() -> None:
    from swarm_env.allocation.lp import least_violation

    rng = np.random.default_rng(1)
    seen = set()
    for _ in range(80):
        M = int(rng.integers(2, 12))
        B, nu, G, h = _rows_problem(rng, M, int(rng.integers(1, 6)))
        k = B.shape[1]
        b = min_feasible_bound(B, nu) * rng.uniform(1.05, 3.0)
        lo, hi = np.full(k, -b), np.full(k, b)
        res = QPAllocator(*B.shape).solve(B, nu, -b, b, G=G, h=h)
        seen.add(res.status)
        assert np.all(np.abs(res.u) <= b)
        if res.status == "optimal":
            assert res.feasible and res.inequality_violation <= 1e-8
            _assert_rows_kkt(B, nu, res.u, lo, hi, G, h, np.ones(k))
        else:
            # the box alone allows B u = nu (b above the LP bound): the rows overrode it
            assert res.status == "overridden" and not res.feasible
            gn = np.linalg.norm(G, axis=1)
            least = least_violation(G / gn[:, None], h / gn, lo, hi)[0]
            # rows as satisfied as can be: their violations are least in squares, so the
            # largest is within sqrt(r) of the least uniform violation (the LP's)
            bound = least * np.sqrt(G.shape[0]) * 1.01 + 1e-8
            assert res.inequality_violation <= bound
    assert seen == {"optimal", "overridden"}


def test_inactive_rows_change_nothing() -> None:
    B, nu = _problem(5, M=8)
    k = B.shape[1]
    b = 1.3 * min_feasible_bound(B, nu)
    plain = QPAllocator(*B.shape).solve(B, nu, -b, b)
    G = np.eye(k)[:3]
    h = np.full(3, 10 * b)  # far above anything in the box
    ruled = QPAllocator(*B.shape).solve(B, nu, -b, b, G=G, h=h)
    assert ruled.status == plain.status == "optimal"
    assert np.allclose(ruled.u, plain.u, atol=1e-9)
    inf_rows = QPAllocator(*B.shape).solve(B, nu, -b, b, G=G, h=np.full(3, np.inf))
    assert np.array_equal(inf_rows.u, plain.u) and inf_rows.inequality_violation == 0.0


def test_rows_win_and_top_priority_rows_stay_exact() -> None:
    rng = np.random.default_rng(7)
    B = _swarm_B(rng, 6)
    nu = rng.normal(size=N + 2)
    b = 3.0 * min_feasible_bound(B, nu)
    # a row that conflicts with B u = nu by construction: the temperature row capped
    # 0.5 below what nu asks of it (the box alone allows B u = nu: b is 3x its LP bound)
    G = B[N : N + 1].copy()
    h = np.array([nu[N] - 0.5])
    res = QPAllocator(*B.shape).solve(B, nu, -b, b, G=G, h=h)
    assert res.status == "overridden"
    assert float(G[0] @ res.u) <= h[0] + 1e-9  # the row holds
    err = B @ res.u - nu
    assert np.max(np.abs(err[:N])) <= 1e-6  # the centre rows exact
    # the temperature took the shortfall; the potential in least squares under them
    assert err[N] == pytest.approx(-0.5, abs=1e-6)
    from test_relaxation import assert_least_squares_under

    assert_least_squares_under(B, nu, res.u, -b, b, G, h)
    np.testing.assert_allclose(res.shortfall, err, atol=1e-12)


def test_box_infeasible_with_rows_is_infeasible_not_overridden() -> None:
    B, nu = _problem(3, M=6)
    k = B.shape[1]
    b = 0.5 * min_feasible_bound(B, nu)
    G = np.zeros((1, k))
    G[0, 0] = 1.0
    res = QPAllocator(*B.shape).solve(B, nu, -b, b, G=G, h=np.array([0.0]))
    assert res.status == "infeasible" and np.all(np.abs(res.u) <= b)
    assert res.u[0] <= 1e-12


def test_warm_working_set_with_rows_matches_cold_solves() -> None:
    rng = np.random.default_rng(11)
    B, nu, G, h = _rows_problem(rng, 8, 3)
    k = B.shape[1]
    b = 1.5 * min_feasible_bound(B, nu)
    warm = QPAllocator(*B.shape)
    methods = []
    for step in range(30):
        Bt = B + 0.002 * step * rng.normal(size=B.shape)
        nut = nu + 0.01 * rng.normal(size=N + 2)
        hot = warm.solve(Bt, nut, -b, b, G=G, h=h)
        cold = QPAllocator(*B.shape).solve(Bt, nut, -b, b, G=G, h=h)
        methods.append(hot.method)
        assert hot.status == cold.status
        assert np.allclose(hot.u, cold.u, atol=1e-7)
        if hot.status == "optimal":
            _assert_rows_kkt(Bt, nut, hot.u, np.full(k, -b), np.full(k, b), G, h, np.ones(k))
    assert "working_set" in methods  # the previous active set was reused


def test_allocator_copies_and_pickles_give_the_same_forces() -> None:
    import copy
    import pickle

    rng = np.random.default_rng(3)
    B, nu, G, h = _rows_problem(rng, 6, 2)
    b = 1.4 * min_feasible_bound(B, nu)
    qp = QPAllocator(*B.shape)
    qp.solve(B, nu, -b, b)  # sets OSQP up
    twin, thawed = copy.deepcopy(qp), pickle.loads(pickle.dumps(qp))
    for step in range(10):
        Bt = B + 0.003 * step
        for rows in ({}, {"G": G, "h": h}):
            a, c, d = (q.solve(Bt, nu, -b, b, **rows) for q in (qp, twin, thawed))
            assert a.status == c.status == d.status
            assert np.array_equal(a.u, c.u) and np.array_equal(a.u, d.u)


@pytest.mark.parametrize(
    ("G", "h", "match"),
    [
        (np.ones((2, 5)), np.ones(2), r"G must have shape \(r, k\) = \(r, 6\)"),
        (np.ones((2, 6)), np.ones(3), "h shape"),
        (np.full((1, 6), np.nan), np.ones(1), "G must be finite"),
        (np.ones((1, 6)), np.array([np.nan]), "h must not contain NaN"),
        (np.ones((1, 6)), None, "both G and h"),
    ],
)
def test_bad_rows_raise(G, h, match) -> None:
    B, nu = _good()
    with pytest.raises(ValueError, match=match):
        allocate(B, nu, lower=-1.0, upper=1.0, G=G, h=h)
    with pytest.raises(ValueError, match="pinv"):
        allocate(B, nu, method="pinv", G=np.ones((1, 6)), h=np.ones(1))


# --------------------------------------------------------------------------- named tolerances


def test_problem_object_and_named_tolerances() -> None:
    """One call's problem defaults its target to nu; the tolerances scale by max(1, |.|)."""
    B, nu = _problem(0)
    k = B.shape[1]
    lo, hi = np.full(k, -1.0), np.full(k, 1.0)
    G, h = np.ones((2, k)) / np.sqrt(k), np.array([0.5, 4.0])
    p = AllocationProblem(B, nu, lo, hi, 1e-6, (G, h))
    assert p.target is nu and p.slack == 0.0 and p.start is None
    assert p.row_tol == TOLERANCES.row * 4.0
    assert p.without_rows().rows is None and p.without_rows().row_tol == 0.0
    u = np.full(k, 0.1)
    assert p.violation(u) == pytest.approx(max(0.0, 0.1 * np.sqrt(k) - 0.5))
    assert p.residual(u) == pytest.approx(float(np.max(np.abs(B @ u - nu))))
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.tol = 1.0  # type: ignore[misc]
    tols = Tolerances()
    assert tols.iteration_limit(10) == 3 * 10 + 50
    assert tols.scaled(1e-9, np.array([0.5])) == 1e-9
    assert tols.scaled(1e-9, np.array([-200.0])) == pytest.approx(2e-7)
    assert 0 < tols.exact_snap < tols.refine_snap <= tols.row < tols.identify_snap
