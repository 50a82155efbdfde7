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
