"""Greedy step (closed form and candidate search), LSPIf/LSTDf plumbing and its errors."""

import numpy as np
import pytest

from mfal.bases import Polynomial
from mfal.lspi import GreedyStep, LSPIf, box_qp_argmin, candidate_grid


def test_box_qp_matches_dense_grid_including_indefinite():
    rng = np.random.default_rng(0)
    P = 200
    Mx = rng.normal(size=(P, 2, 2))
    H = 0.5 * (Mx + Mx.transpose(0, 2, 1))           # indefinite in general
    g, c = rng.normal(size=(P, 2)) * 2, rng.normal(size=P)
    u, q = box_qp_argmin(H, g, c, np.zeros(2), np.ones(2))
    grid = candidate_grid([0, 0], [1, 1], 201)
    qg = (np.einsum("ci,pij,cj->pc", grid, H, grid) + g @ grid.T + c[:, None]).min(axis=1)
    assert np.all(q <= qg + 1e-12) and np.all(q >= qg - 1e-4)
    assert np.all((u >= 0) & (u <= 1))


def test_box_qp_degenerate_curvature_gives_finite_exact_minima():
    # zero, linear-only and rank-one Hessians: stationary points do not exist on some faces
    rng = np.random.default_rng(7)
    P = 300
    v = rng.normal(size=(P, 2))
    H = np.zeros((P, 2, 2))
    H[100:200] = np.einsum("pi,pj->pij", v[100:200], v[100:200])     # PSD, rank one
    H[200:] = -np.einsum("pi,pj->pij", v[200:], v[200:])             # concave along v
    g, c = rng.normal(size=(P, 2)), rng.normal(size=P)
    lo, hi = np.array([-1.0, 0.0]), np.array([0.5, 2.0])
    u, q = box_qp_argmin(H, g, c, lo, hi)
    assert np.all(np.isfinite(u)) and np.all((u >= lo) & (u <= hi))
    np.testing.assert_allclose(np.einsum("pi,pij,pj->p", u, H, u) + np.sum(g * u, 1) + c, q,
                               rtol=1e-12, atol=1e-12)
    grid = candidate_grid(lo, hi, 301)
    qg = (np.einsum("ci,pij,cj->pc", grid, H, grid) + g @ grid.T + c[:, None]).min(axis=1)
    assert np.all(q <= qg + 1e-12) and np.all(q >= qg - 1e-3)
    # a linear objective: the minimiser is the corner against the gradient
    np.testing.assert_array_equal(u[:100], np.where(g[:100] > 0, lo, hi))


def test_box_qp_extreme_scales_and_non_finite_input():
    lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    # a subnormal curvature (1 / den overflows) and a huge one (a d - b b overflows)
    H = np.array([[[1e-320, 0.0], [0.0, 1.0]], [[1e160, 1e160], [1e160, 1e160]]])
    g, c = np.array([[0.0, 0.0], [1.0, -1.0]]), np.zeros(2)
    u, q = box_qp_argmin(H, g, c, lo, hi)
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(q))
    assert q[0] <= 1e-300 and abs(u[0, 1]) < 1e-12   # the minimum 0 at u1 = 0, any u0
    np.testing.assert_allclose(u[1, 0] + u[1, 1], 0.0, atol=1e-6)   # on the valley u0 = -u1
    # non-finite coefficients have no minimum: NaN, not a corner passed off as one
    u, q = box_qp_argmin(np.array([[[np.nan, 0], [0, 1.0]], [[1.0, 0], [0, 1.0]]]),
                         np.zeros((2, 2)), np.zeros(2), lo, hi)
    assert np.all(np.isnan(u[0])) and np.isnan(q[0]) and q[1] == 0.0


def test_box_qp_unbounded_raises():
    with pytest.raises(ValueError, match=r"^greedy step: phi\(x, u\)\^T theta is unbounded below"):
        box_qp_argmin(-np.ones((1, 1, 1)), np.zeros((1, 1)), np.zeros(1), -np.inf, np.inf)


def test_candidate_search_with_refinement_approaches_closed_form():
    rng = np.random.default_rng(1)
    basis = Polynomial(2, 2, degree=2, scale=([-1, -1, 0, 0], [1, 1, 1, 1]))
    states = rng.uniform(-1, 1, (100, 2))
    theta = rng.normal(size=basis.size)
    theta[[i for i, e in enumerate(basis.exponents) if tuple(e[2:]) in ((2, 0), (0, 2))]] += 3
    exact = GreedyStep(basis, states, np.zeros(2), np.ones(2))
    coarse = GreedyStep(basis, states, np.zeros(2), np.ones(2), candidates=5, refine=0,
                        closed_form=False)
    fine = GreedyStep(basis, states, np.zeros(2), np.ones(2), candidates=5, refine=6,
                      closed_form=False)
    q_exact, q_coarse, q_fine = exact(theta)[2], coarse(theta)[2], fine(theta)[2]
    assert np.all(q_exact <= q_fine + 1e-12) and np.all(q_fine <= q_coarse + 1e-12)
    assert np.max(q_fine - q_exact) < 1e-3 < np.max(q_coarse - q_exact)
    u, phi, q = fine(theta)
    np.testing.assert_allclose(phi, basis(states, u))
    np.testing.assert_allclose(q, phi @ theta)


def _problem(M=30, seed=0, **kw):
    rng = np.random.default_rng(seed)
    x, u = rng.uniform(-1, 1, (M, 1)), rng.uniform(-1, 1, (M, 1))
    basis = Polynomial(1, 1, degree=2)
    return LSPIf(basis, x, u, 0.9 * x + 0.1 * u, np.array([[0.5]]), 3, (-1, 1), **kw)


def test_lstdf_matrix_rhs_equals_columnwise_solves():
    lspi = _problem()
    rng = np.random.default_rng(2)
    R, H = rng.normal(size=(30, 3)), rng.normal(size=(30, 3))
    policy = lspi.optimise(R[:, 0], H[:, 0])
    both, _ = lspi.evaluate(policy, R, H)
    for f in range(3):
        one, _ = lspi.evaluate(policy, R[:, [f]], H[:, [f]])
        np.testing.assert_allclose(one[:, 0], both[:, f], rtol=1e-12)
    assert policy.start_values[0] == pytest.approx(both[0, 0], rel=1e-10)


def test_lspi_errors():
    with pytest.raises(ValueError, match="singular"):
        _problem(M=4, ridge=0.0)
    with pytest.raises(ValueError, match="^horizon:"):
        LSPIf(Polynomial(1, 1, degree=2), np.zeros((5, 1)), np.zeros((5, 1)), np.zeros((5, 1)),
              np.zeros((1, 1)), 0, (-1, 1))
    with pytest.raises(ValueError, match="^x_next: expected 1 columns"):
        LSPIf(Polynomial(1, 1, degree=2), np.zeros((5, 1)), np.zeros((5, 1)), np.zeros((5, 2)),
              np.zeros((1, 1)), 2, (-1, 1))
    for bounds in ((-1, 1, 2), None, ([0, 1], [1, 2])):   # not a pair; wrong size for nu = 1
        with pytest.raises(ValueError, match="^control_bounds:"):
            LSPIf(Polynomial(1, 1, degree=2), np.zeros((5, 1)), np.zeros((5, 1)),
                  np.zeros((5, 1)), np.zeros((1, 1)), 2, bounds)
    lspi = _problem()
    with pytest.raises(ValueError, match="^costs:"):
        lspi.optimise(np.zeros(29), np.zeros(30))
    with pytest.raises(ValueError, match="^control_bounds: a candidate search needs finite"):
        GreedyStep(Polynomial(1, 1, degree=3), np.zeros((2, 1)), -np.inf, np.inf)


def test_support_radius_keeps_greedy_actions_near_the_data():
    rng = np.random.default_rng(5)
    basis = Polynomial(1, 1, degree=3)                       # cubic in u: candidate search
    data = np.column_stack([rng.uniform(-1, 1, 200), rng.uniform(-1, 0, 200)])  # u <= 0 only
    states = rng.uniform(-1, 1, (50, 1))
    theta = np.zeros(basis.size)
    theta[[i for i, e in enumerate(basis.exponents) if tuple(e) == (0, 1)]] = -1.0  # wants u = 1
    lo, hi = np.array([-1.0]), np.array([1.0])
    free = GreedyStep(basis, states, lo, hi, candidates=21, refine=0)
    held = GreedyStep(basis, states, lo, hi, candidates=21, refine=0, support=data,
                      support_radius=0.15)
    assert np.all(free(theta)[0] == 1.0)
    assert np.all(held(theta)[0] <= 0.15 + 1e-12)
    # refinement must not walk the action off the support either
    refined = GreedyStep(basis, states, lo, hi, candidates=21, refine=4, support=data,
                         support_radius=0.15)
    u = refined(theta)[0]
    assert np.all(u <= 0.15 + 1e-12) and np.any(u > held(theta)[0] + 1e-6)
    with pytest.raises(ValueError, match="^support:"):
        GreedyStep(basis, states, lo, hi, support_radius=0.1)


def test_clipped_backups_follow_the_data_cost_bounds():
    # the clipped LSPIf equals a hand-written recursion that clips each greedy value to
    # [n min j + min h, n max j + max h] with n steps to go after the next state
    rng = np.random.default_rng(0)
    x, u = rng.uniform(-1, 1, (40, 1)), rng.uniform(-1, 1, (40, 1))
    basis = Polynomial(1, 1, degree=3)
    lspi = LSPIf(basis, x, u, 1.1 * x + 0.5 * u, np.array([[0.5]]), 4, (-1, 1),
                 clip_values=True, candidates=21, refine=0)
    j, h = 0.1 * u[:, 0] ** 2, -3.0 * (1.1 * x + 0.5 * u)[:, 0] ** 2
    policy = lspi.optimise(j, h)
    Phi, A = basis(x, u), basis(x, u).T @ basis(x, u)
    theta = np.linalg.solve(A, Phi.T @ (j + h))
    clipped = 0
    for t in (2, 1, 0):
        v = lspi.greedy_next(theta)[2]
        n = 4 - t - 1
        lo, hi = n * j.min() + h.min(), n * j.max() + h.max()
        clipped += np.count_nonzero((v < lo) | (v > hi))
        theta = np.linalg.solve(A, Phi.T @ (j + np.clip(v, lo, hi)))
        np.testing.assert_allclose(policy.theta[t], theta, rtol=1e-8, atol=1e-10)
    assert clipped > 0  # the case exercises the clip


def test_evaluation_ridge_changes_lstdf_only():
    """LSTDf with its own ridge equals LSTDf of an LSPIf built with that ridge, for the
    policy of the first; the policy step itself is unchanged."""
    base, split, other = _problem(ridge=1e-3), _problem(ridge=1e-3, evaluation_ridge=0.3), \
        _problem(ridge=0.3)
    R, H = (np.c_[base.x[:, 0] ** 2, base.u[:, 0] ** 2],
            np.c_[base.x_next[:, 0] ** 2, 0 * base.u[:, 0]])
    p_base, p_split = base.optimise(R.sum(1), H.sum(1)), split.optimise(R.sum(1), H.sum(1))
    np.testing.assert_array_equal(p_base.theta, p_split.theta)
    v_split, _ = split.evaluate(p_split, R, H)
    v_other, _ = other.evaluate(p_split, R, H)
    v_base, _ = base.evaluate(p_base, R, H)
    np.testing.assert_allclose(v_split, v_other, rtol=1e-12)
    assert np.max(np.abs(v_split - v_base)) > 1e-4  # the ridge matters at this size
    with pytest.raises(ValueError, match="^evaluation_ridge:"):
        _problem(evaluation_ridge=-1.0)
