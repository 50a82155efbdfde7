"""The elastic QP (allocation/elastic.py): exact penalties give the hard answer when it
exists, and the least row excess (largest first) and the center exact when it does not."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from swarm_env.allocation import QPAllocator, min_feasible_bound
from swarm_env.allocation.elastic import elastic_solve
from swarm_env.allocation.lp import least_violation, min_residual_lp
from swarm_env.allocation.result import default_priorities

K = 16


def _problem(seed: int, rows: int = 10):
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(4, K))
    nu = rng.normal(size=4) * 3.0
    G = rng.normal(size=(rows, K))
    G /= np.linalg.norm(G, axis=1)[:, None]
    return rng, B, nu, G


@pytest.mark.parametrize("seed", range(6))
def test_feasible_rows_give_the_hard_qp_optimum(seed):
    """Rows that can hold with B u = nu: the exact-penalty answer is the hard QP's."""
    rng, B, nu, G = _problem(seed)
    bound = 2.0 * min_feasible_bound(B, nu)
    u_free = np.linalg.lstsq(B, nu, rcond=None)[0]
    h = G @ u_free - rng.uniform(0.0, 0.5, G.shape[0])  # the min-norm answer violates them
    lp = min_residual_lp(B, nu, -np.full(K, bound), np.full(K, bound), G, h)
    if lp is None or lp[0] > 1e-9:
        pytest.skip("this draw's rows conflict with B u = nu")
    lo, hi = np.full(K, -bound), np.full(K, bound)
    sol = elastic_solve(B, nu, np.ones(K), default_priorities(4), lo, hi, sp.csr_matrix(G), h,
                        tol=1e-9, exact=True)  # fmt: skip
    assert sol.converged
    assert np.abs(B @ sol.u - nu).max() <= 1e-7
    assert sol.row_excess.max() <= 1e-8
    # the dense allocator (exact dual and active-set answers) solves the same QP
    ref = QPAllocator(4, K).solve(B, nu, lo, hi, G=G, h=h)
    assert ref.status == "optimal"
    np.testing.assert_allclose(sol.u, ref.u, atol=1e-6)


@pytest.mark.parametrize("seed", range(6))
def test_rows_the_box_cannot_meet_give_way_by_the_least_largest_excess(seed):
    rng, B, nu, G = _problem(seed)
    bound = 1.0
    lo, hi = np.full(K, -bound), np.full(K, bound)
    # rows asking for more than the box has: sum |g_j| bound < h violated on purpose
    h = -np.abs(G).sum(axis=1) * bound * rng.uniform(0.5, 1.2, G.shape[0])
    t_min, _, _ = least_violation(G, h, lo, hi)
    assert t_min > 1e-3
    sol = elastic_solve(B, nu, np.ones(K), default_priorities(4), lo, hi, sp.csr_matrix(G), h,
                        tol=1e-9)  # fmt: skip
    assert sol.converged
    assert np.all(np.abs(sol.u) <= bound + 1e-12)  # the box holds
    # the largest excess first (within a percent: its weight is TAU_WEIGHT times the
    # sum's, not infinitely more, and only ten rows can trade), then the sum: at most
    # the uniform relaxation's
    assert t_min - 1e-7 <= sol.row_excess.max() <= 1.01 * t_min
    assert sol.row_excess.sum() <= t_min * G.shape[0] + 1e-7


@pytest.mark.parametrize("seed", range(4))
def test_rows_that_never_bind_leave_the_relaxed_answer_as_it_was(seed):
    """A relaxed tick with rows added that hold by a wide margin (a pair just entering the
    neighbour search's reach): the same forces, so the answer does not jump with the
    number of rows passed."""
    rng, B, nu, G = _problem(seed)
    lo, hi = np.full(K, -1.0), np.full(K, 1.0)
    h = -np.abs(G).sum(axis=1) * rng.uniform(0.5, 1.2, G.shape[0])  # the box cannot meet
    far = rng.normal(size=(30, K))
    far /= np.linalg.norm(far, axis=1)[:, None]
    G2, h2 = np.vstack([G, far]), np.concatenate([h, np.full(30, 10.0 * K)])
    a, b = (
        elastic_solve(
            B, nu, np.ones(K), default_priorities(4), lo, hi, sp.csr_matrix(g), hh, tol=1e-9
        )  # fmt: skip
        for g, hh in ((G, h), (G2, h2))
    )
    assert a.converged and b.converged and a.row_excess.max() > 1e-3
    assert np.all(b.row_excess[G.shape[0] :] == 0.0)
    np.testing.assert_allclose(b.u, a.u, atol=1e-5)


@pytest.mark.parametrize("seed", range(6))
def test_the_center_is_exact_whenever_the_box_and_rows_allow(seed):
    rng, B, nu, G = _problem(seed, rows=6)
    top = min_feasible_bound(B[:2], nu[:2])
    full = min_feasible_bound(B, nu)
    bound = 0.5 * (top + full)  # the center reachable, the whole nu not
    lo, hi = np.full(K, -bound), np.full(K, bound)
    h = np.full(G.shape[0], 10.0 * bound * K)  # rows that never bind
    sol = elastic_solve(B, nu, np.ones(K), default_priorities(4), lo, hi, sp.csr_matrix(G), h,
                        tol=1e-9)  # fmt: skip
    assert sol.converged and sol.top_exact
    assert np.abs((B @ sol.u - nu)[:2]).max() <= 1e-7
    assert np.abs((B @ sol.u - nu)[2:]).max() > 1e-3  # T or J gave way
    assert sol.row_excess.max() == 0.0


@pytest.mark.parametrize("seed", range(4))
def test_sparse_and_dense_rows_agree_in_the_allocator(seed):
    """The same rows as a dense array (dual and active set) and as a sparse matrix (the
    elastic QP): the same forces, whether the rows override B u = nu or not."""
    rng, B, nu, G = _problem(seed)
    bound = 2.0 * min_feasible_bound(B, nu)
    lo, hi = np.full(K, -bound), np.full(K, bound)
    u_free = np.linalg.lstsq(B, nu, rcond=None)[0]
    for shift in (0.2, 3.0):  # a little (optimal), a lot (overridden, likely)
        h = G @ u_free - shift * rng.uniform(0.5, 1.0, G.shape[0])
        dense = QPAllocator(4, K).solve(B, nu, lo, hi, G=G, h=h)
        sparse = QPAllocator(4, K).solve(B, nu, lo, hi, G=sp.csr_matrix(G), h=h)
        assert dense.status == sparse.status
        if dense.status == "optimal":
            np.testing.assert_allclose(sparse.u, dense.u, atol=1e-6)
        # rows the box cannot meet give way on both paths, by as little on the sparse
        assert sparse.inequality_violation <= max(1e-7, 1.01 * dense.inequality_violation)
        # the center exact on both paths whenever one holds it
        if np.abs(dense.shortfall if dense.shortfall is not None else 0).max() <= 1e-6:
            continue
        assert np.abs((B @ sparse.u - nu)[:2]).max() <= max(
            1e-6, np.abs((B @ dense.u - nu)[:2]).max() + 1e-6
        )
