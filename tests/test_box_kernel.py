"""The compiled box dual (swarm_env.allocation.box_kernel) against the QP's definition."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_env.allocation import QPAllocator, allocate, box_kernel, min_feasible_bound
from swarm_env.allocation.dual import dual_solve

pytestmark = pytest.mark.skipif(not box_kernel.available(), reason="numba not installed")


def _case(seed: int, M: int, where: float):
    """A swarm problem (test_allocation's formulas) with a symmetric bound ``where`` of
    the way from the least feasible bound to the pinv peak (< 0: below the least)."""
    from test_allocation import _problem

    B, nu = _problem(seed, M)
    peak = float(np.max(np.abs(allocate(B, nu, method="pinv").u)))
    least = min_feasible_bound(B, nu)
    b = least + where * (peak - least) if where >= 0 else (1 + where) * least
    k = B.shape[1]
    w = np.random.default_rng(seed + 1000).uniform(0.5, 3.0, k)
    return B, nu, w, np.full(k, -b), np.full(k, b)


@pytest.mark.parametrize("M", [3, 6, 20, 100])
@pytest.mark.parametrize("seed", range(4))
def test_active_box_answer_is_the_kkt_optimum_to_rounding(seed: int, M: int) -> None:
    from test_allocation import _assert_qp_kkt

    B, nu, w, lo, hi = _case(seed, M, 0.5)
    sol = box_kernel.box_dual(B, nu, w, lo, hi, None, tol=1e-9)
    assert sol.status == "converged" and sol.active
    # the last step is the active set's exact solution: B u = nu to rounding
    assert np.max(np.abs(B @ sol.u - nu)) <= 1e-12 * max(1.0, np.abs(nu).max())
    _assert_qp_kkt(B, nu, sol.u, lo, hi, w, tol=1e-12)
    # u is the dual's u(y): the multipliers certify it
    assert np.allclose(sol.u, np.clip(B.T @ sol.y / w, lo, hi), rtol=0, atol=1e-10)


@pytest.mark.parametrize("seed", range(4))
def test_same_optimum_as_the_numpy_dual(seed: int) -> None:
    B, nu, w, lo, hi = _case(seed, 20, 0.3)
    m = B.shape[0]
    ref = dual_solve(B, nu, m, w, lo, hi, np.full(m, np.inf), None, tol=1e-10)
    sol = box_kernel.box_dual(B, nu, w, lo, hi, None, tol=1e-10)
    assert ref.status == sol.status == "converged"
    assert np.allclose(sol.u, ref.u, rtol=0, atol=1e-8)


@pytest.mark.parametrize("seed", range(4))
def test_box_below_the_least_feasible_bound_is_proved_infeasible(seed: int) -> None:
    B, nu, w, lo, hi = _case(seed, 20, -0.5)  # half the least feasible bound
    sol = box_kernel.box_dual(B, nu, w, lo, hi, None, tol=1e-9)
    assert sol.status == "infeasible"
    assert np.all(sol.u >= lo) and np.all(sol.u <= hi)


def test_inactive_box_gives_the_pseudo_inverse() -> None:
    B, nu, w, _, _ = _case(0, 20, 0.5)
    ref = allocate(B, nu, weights=w, method="pinv")
    b = 2.0 * float(np.max(np.abs(ref.u)))  # the bound above the (weighted) pinv peak
    lo, hi = np.full(B.shape[1], -b), np.full(B.shape[1], b)
    sol = box_kernel.box_dual(B, nu, w, lo, hi, None, tol=1e-10)
    assert sol.status == "converged" and not sol.active
    assert np.allclose(sol.u, ref.u, rtol=0, atol=1e-10)


def test_warm_start_at_the_answer_takes_no_step() -> None:
    B, nu, w, lo, hi = _case(1, 50, 0.5)
    first = box_kernel.box_dual(B, nu, w, lo, hi, None, tol=1e-9)
    again = box_kernel.box_dual(B, nu, w, lo, hi, first.y, tol=1e-9)
    assert first.iterations >= 1 and again.iterations == 0
    assert np.array_equal(again.u, first.u) or np.allclose(again.u, first.u, atol=1e-12)


def test_allocator_along_a_rollout_is_optimal_and_warm() -> None:
    """The allocator's box-only calls go through the kernel, warm from the last call's
    multipliers; every answer is the KKT optimum, the same as a cold allocator's."""
    from test_allocation import _assert_qp_kkt

    from benchmarks.allocation import _rollout

    Bs, nus = _rollout(60, 40, np.random.default_rng(3))
    peak = float(np.max(np.abs(allocate(Bs[0], nus[0], method="pinv").u)))
    least = min_feasible_bound(Bs[0], nus[0])
    b = least + 0.5 * (peak - least)
    k = Bs[0].shape[1]
    warm = QPAllocator(Bs[0].shape[0], k)
    methods = set()
    for B, nu in zip(Bs, nus, strict=True):
        res = warm.solve(B, nu, -b, b)
        cold = QPAllocator(B.shape[0], k).solve(B, nu, -b, b)
        methods.add(res.method)
        assert res.status == "optimal" and res.feasible
        _assert_qp_kkt(B, nu, res.u, np.full(k, -b), np.full(k, b), np.ones(k), tol=1e-9)
        assert np.allclose(res.u, cold.u, rtol=0, atol=1e-8)
    assert methods == {"dual"}
    assert warm.has_warm_start  # the next call starts from these multipliers
