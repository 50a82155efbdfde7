"""The sparse rows' compiled dual (allocation/rows_kernel.py): its answers meet the KKT
conditions of the QP with rows, agree with the interior-point method, start where the
last call ended (row ids), and prove infeasibility when the rows override B u = nu."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from swarm_env.allocation import QPAllocator
from swarm_env.allocation.elastic import elastic_solve
from swarm_env.allocation.result import default_priorities
from swarm_env.allocation.rows_kernel import available, rows_dual_sparse
from swarm_env.errors import InvalidValueError

pytestmark = pytest.mark.skipif(not available(), reason="numba is not installed")

K = 60  # 30 members in the plane
ROWS = 90


def _rows(rng: np.random.Generator, rows: int = ROWS) -> sp.csr_matrix:
    """Unit-norm rows on one member's two forces or on two members' four (a swarm's grip
    and barrier rows)."""
    members = K // 2
    data, cols, ptr = [], [], [0]
    for _ in range(rows):
        pick = rng.choice(members, size=rng.integers(1, 3), replace=False)
        c = np.sort(np.concatenate([2 * pick, 2 * pick + 1]))
        g = rng.normal(size=c.size)
        data.append(g / np.linalg.norm(g))
        cols.append(c)
        ptr.append(ptr[-1] + c.size)
    return sp.csr_matrix((np.concatenate(data), np.concatenate(cols), ptr), shape=(rows, K))


def _feasible(seed: int):
    """A QP whose rows bind at the optimum and which has a feasible point (``u_feas``)."""
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(4, K))
    bound = 3.0
    u_feas = rng.uniform(-0.5 * bound, 0.5 * bound, K)
    nu = B @ u_feas
    G = _rows(rng)
    h = G @ u_feas + rng.uniform(0.0, 0.3, ROWS)  # u_feas meets every row
    lo, hi = np.full(K, -bound), np.full(K, bound)
    return B, nu, lo, hi, G, h


def _solve(B, nu, lo, hi, G, h, y0=None, mu0=None, block=2):
    return rows_dual_sparse(
        B, nu, np.ones(K), lo, hi, G, h, y0, mu0, tol=1e-9, row_tol=1e-10, block=block,
        max_iter=60,
    )  # fmt: skip


@pytest.mark.parametrize("seed", range(8))
def test_the_dual_answer_meets_the_kkt_conditions_and_is_the_interior_point_optimum(seed):
    B, nu, lo, hi, G, h = _feasible(seed)
    pinv = np.linalg.pinv(B) @ nu
    assert (G @ np.clip(pinv, lo, hi) > h).sum() >= 3  # the rows matter
    sol = _solve(B, nu, lo, hi, G, h)
    assert sol.status == "converged"
    u, y, mu = sol.u, sol.y, sol.mu
    # primal feasibility: the box, B u = nu and the rows
    assert np.all((lo <= u) & (u <= hi))
    assert np.abs(B @ u - nu).max() <= 1e-9
    assert (G @ u - h).max() <= 1e-10
    # dual feasibility and complementarity: mu <= 0, zero where a row has slack
    assert mu.max() <= 0.0 and (mu < 0).sum() >= 1
    slack = h - G @ u
    assert np.abs(mu * slack).max() <= 1e-8
    # stationarity: u = clip(W^-1 (B' y + G' mu)) (W = I), the dual's own form
    np.testing.assert_allclose(u, np.clip(B.T @ y + G.T @ mu, lo, hi), atol=1e-9)
    # and the interior-point method on the same QP (exact penalties) agrees
    ref = elastic_solve(B, nu, np.ones(K), default_priorities(4), lo, hi, G, h,
                        tol=1e-9, exact=True)  # fmt: skip
    assert ref.converged
    np.testing.assert_allclose(u, ref.u, atol=1e-6)
    if sol.exact:  # the active set's exact solution: B u = nu to rounding
        assert np.abs(B @ u - nu).max() <= 1e-11 * max(1.0, np.abs(nu).max())


@pytest.mark.parametrize("seed", range(6))
def test_eliminating_each_members_rows_changes_the_work_not_the_answer(seed):
    """Newton steps with the one-member rows eliminated member by member (block 2) and
    with every row in one dense system (block 1): the same iterates to rounding."""
    B, nu, lo, hi, G, h = _feasible(seed)
    members = _solve(B, nu, lo, hi, G, h, block=2)
    dense = _solve(B, nu, lo, hi, G, h, block=1)
    assert members.status == dense.status == "converged"
    assert members.iterations == dense.iterations
    np.testing.assert_allclose(members.u, dense.u, atol=1e-9)
    np.testing.assert_allclose(members.mu, dense.mu, atol=1e-7 * max(1.0, np.abs(dense.mu).max()))


@pytest.mark.parametrize("seed", range(4))
def test_started_from_its_own_answer_the_dual_takes_no_step(seed):
    B, nu, lo, hi, G, h = _feasible(seed)
    sol = _solve(B, nu, lo, hi, G, h)
    again = _solve(B, nu, lo, hi, G, h, sol.y, sol.mu)
    assert sol.iterations >= 2
    assert again.status == "converged" and again.iterations == 0
    np.testing.assert_allclose(again.u, sol.u, atol=1e-12)


def test_rows_that_override_b_u_eq_nu_are_proven_infeasible():
    B, nu, lo, hi, G, h = _feasible(0)
    # a row that is B's first row itself, asking for less than nu_0: no u has both
    extra = B[:1] / np.linalg.norm(B[0])
    Gx = sp.vstack([G, sp.csr_matrix(extra)], format="csr")
    hx = np.concatenate([h, [(nu[0] - 1.0) / np.linalg.norm(B[0])]])
    sol = _solve(B, nu, lo, hi, Gx, hx)
    assert sol.status == "infeasible"
    # the allocator says so: the rows overrode B u = nu (the box alone allowed it), the
    # rows hold and the shortfall names the rows of B that gave way
    res = QPAllocator(4, K).solve(B, nu, lo, hi, G=Gx, h=hx)
    assert res.status == "overridden" and not res.feasible
    assert res.inequality_violation <= 1e-7
    assert res.shortfall[0] <= -1.0 + 1e-6  # the row asked for nu_0 - 1 at most


@pytest.mark.parametrize("block", [1, 2])
def test_row_ids_warm_start_and_change_nothing_but_the_iterations(block):
    """Along a drifting sequence the ids let each call start from the last multipliers:
    fewer Newton steps, the same forces (within the tolerances), with every row in one
    system (block 1) or each member's rows eliminated (block 2, as the swarm runs it)."""
    B, nu, lo, hi, G, h = _feasible(3)
    rng = np.random.default_rng(30)
    ids = np.arange(ROWS) * 7 + 3  # any distinct integers
    named = QPAllocator(4, K, block=block)
    anonymous = QPAllocator(4, K, block=block)
    steps_named = steps_anon = 0
    for _ in range(12):
        a = named.solve(B, nu, lo, hi, G=G, h=h, row_ids=ids)
        b = anonymous.solve(B, nu, lo, hi, G=G, h=h)
        assert a.status == b.status == "optimal" and a.method == b.method == "dual"
        np.testing.assert_allclose(a.u, b.u, atol=1e-6)
        steps_named += a.iterations
        steps_anon += b.iterations
        # the next call: the rows reordered (their ids with them), the targets drifted
        order = rng.permutation(ROWS)
        G, h, ids = G[order], h[order] + 0.01 * rng.uniform(0, 1, ROWS), ids[order]
        nu = nu + 0.01 * rng.normal(size=4)
    assert steps_named < steps_anon


@pytest.mark.parametrize(
    "ids, match",
    [(np.arange(ROWS - 1), r"one id per row of h \(90\)"), (np.linspace(0, 1, ROWS), "dtype")],
)
def test_bad_row_ids_are_refused_by_name(ids, match):
    B, nu, lo, hi, G, h = _feasible(0)
    with pytest.raises(InvalidValueError, match=match):
        QPAllocator(4, K).solve(B, nu, lo, hi, G=G, h=h, row_ids=ids)
