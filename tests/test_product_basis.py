"""Bases quadratic in the controls: structure, closed-form greedy step, LSTDf vs Monte Carlo."""

import numpy as np
import pytest
from lqr_reference import DT, HORIZON, MASS, START_STATES, riccati_values

from mfal.bases import GraphLaplacian, Polynomial, QuadraticInU, Stacked
from mfal.lspi import GreedyStep, LSPIf, candidate_grid
from mfal.model_free import ModelFreeOracle
from mfal.product_basis import GaussianGrid, QuadraticInControls
from models import point_mass, wrist
from ocp import OCP, hitting_basis, quadratic_basis, solve_ilqg
from studies.auxiliary import auxiliary_transitions

BOX = ([-1.0, -5.0], [2.0, 5.0])
UBOX = ([0.0, -1.0], [1.0, 3.0])


def _basis(points=4, width=1.0, linear=True):
    return QuadraticInControls(GaussianGrid(BOX, points, width, linear=linear), 2,
                               control_scale=UBOX)


def test_features_are_the_product_of_state_features_and_control_monomials():
    rng = np.random.default_rng(0)
    x, u = rng.uniform(*BOX, (50, 2)), rng.uniform(*UBOX, (50, 2))
    basis = _basis()
    assert basis.size == (1 + 2 + 16) * 6 and basis.quadratic_in_u
    psi = basis.state_basis(x, np.zeros((50, 0)))
    s = (u - np.array(UBOX[0])) / (np.array(UBOX[1]) - np.array(UBOX[0]))
    m = np.stack([np.ones(50), s[:, 0], s[:, 1], s[:, 0] ** 2, s[:, 0] * s[:, 1], s[:, 1] ** 2], 1)
    np.testing.assert_allclose(basis(x, u), np.einsum("ps,pc->psc", psi, m).reshape(50, -1),
                               rtol=1e-13, atol=1e-13)
    # state part: constant, scaled state, then bumps peaking at the grid centres
    xs = 2 * (x - np.array(BOX[0])) / (np.array(BOX[1]) - np.array(BOX[0])) - 1
    np.testing.assert_allclose(psi[:, :3], np.c_[np.ones(50), xs], rtol=1e-13)
    corner = np.array([BOX[0]])
    assert basis.state_basis(corner, np.zeros((1, 0)))[0, 3] == pytest.approx(1.0)


def test_quadratic_form_reproduces_the_features_at_any_control():
    rng = np.random.default_rng(1)
    basis = _basis(points=3)
    x = rng.uniform(*BOX, (20, 2))
    form = basis.u_quadratic_form(x)
    theta = rng.normal(size=basis.size)
    H, g, c = form.coefficients(theta)
    for _ in range(5):
        u = rng.uniform(*UBOX, (20, 2))
        q = np.einsum("pi,pij,pj->p", u, H, u) + np.einsum("pi,pi->p", g, u) + c
        np.testing.assert_allclose(q, basis(x, u) @ theta, rtol=1e-10, atol=1e-10)


def test_closed_form_greedy_step_beats_a_fine_grid():
    rng = np.random.default_rng(2)
    basis = _basis(points=3)
    x = rng.uniform(*BOX, (100, 2))
    theta = rng.normal(size=basis.size)
    u, phi, q = GreedyStep(basis, x, np.array(UBOX[0]), np.array(UBOX[1]))(theta)
    assert np.all((u >= np.array(UBOX[0])) & (u <= np.array(UBOX[1])))
    np.testing.assert_allclose(phi @ theta, q, rtol=1e-10, atol=1e-10)
    grid = candidate_grid(UBOX[0], UBOX[1], 101)
    qg = np.array([(basis(np.repeat(xi[None], len(grid), 0), grid) @ theta).min() for xi in x])
    assert np.all(q <= qg + 1e-10) and np.max(qg - q) < 1e-2


def test_any_state_basis_can_be_used():
    rng = np.random.default_rng(3)
    lap = GraphLaplacian(8, k=6, kernel_width=0.5, reference=40, rng=rng, scale=BOX)
    basis = QuadraticInControls(lap, 2, control_scale=UBOX)
    x, u = rng.uniform(*BOX, (10, 2)), rng.uniform(*UBOX, (10, 2))
    none = np.zeros((10, 0))
    psi = lap(x, none)  # 8 state features
    grid = QuadraticInControls(GaussianGrid(BOX, 2), 2, control_scale=UBOX)
    m = grid(x, u).reshape(10, -1, 6)[:, 0] / grid.state_basis(x, none)[:, :1]  # (1, u, uu')
    np.testing.assert_allclose(basis(x, u), np.einsum("ps,pc->psc", psi, m).reshape(10, 48),
                               rtol=1e-10, atol=1e-12)
    theta = rng.normal(size=48)
    H, g, c = basis.u_quadratic_form(x).coefficients(theta)
    q = np.einsum("pi,pij,pj->p", u, H, u) + np.einsum("pi,pi->p", g, u) + c
    np.testing.assert_allclose(q, basis(x, u) @ theta, rtol=1e-10, atol=1e-10)


def test_a_stacked_state_basis_gives_the_product_of_its_parts():
    rng = np.random.default_rng(4)
    lap = GraphLaplacian(6, k=6, kernel_width=0.5, reference=40, rng=rng,
                         scale=([-2.0, -6.0], [3.0, 6.0]))   # a box of its own
    trend = Polynomial(2, 0, degree=1, scale=BOX)
    state = Stacked(trend, lap)
    basis = QuadraticInControls(state, 2, control_scale=UBOX)
    x, u = rng.uniform(*BOX, (15, 2)), rng.uniform(*UBOX, (15, 2))
    none = np.zeros((15, 0))
    psi = np.hstack([trend(x, none), lap(x, none)])
    np.testing.assert_allclose(state(x, none), psi, rtol=1e-12, atol=1e-12)
    expected = QuadraticInControls(GaussianGrid(BOX, 2), 2, control_scale=UBOX)
    m = expected(x, u).reshape(15, -1, 6)[:, 0] / expected.state_basis(x, none)[:, :1]
    np.testing.assert_allclose(basis(x, u), np.einsum("ps,pc->psc", psi, m).reshape(15, -1),
                               rtol=1e-10, atol=1e-12)


def test_a_separate_control_state_basis_carries_only_the_u_terms():
    rng = np.random.default_rng(5)
    fine, coarse = GaussianGrid(BOX, 4), GaussianGrid(BOX, 2)
    basis = QuadraticInControls(fine, 2, control_scale=UBOX, control_state_basis=coarse)
    assert basis.size == fine.size + coarse.size * 5 and basis.unpenalised == ()
    x, u = rng.uniform(*BOX, (30, 2)), rng.uniform(*UBOX, (30, 2))
    none = np.zeros((30, 0))
    one = _basis(points=2)  # (psi_u (x) m)(x, u), the constant monomial first
    expected = np.hstack([fine(x, none), one(x, u).reshape(30, -1, 6)[:, :, 1:].reshape(30, -1)])
    np.testing.assert_allclose(basis(x, u), expected, rtol=1e-13, atol=1e-13)
    # the factored form: coefficients, values and features agree with phi
    form = basis.u_quadratic_form(x)
    theta, Theta = rng.normal(size=basis.size), rng.normal(size=(basis.size, 3))
    H, g, c = form.coefficients(theta)
    q = np.einsum("pi,pij,pj->p", u, H, u) + np.einsum("pi,pi->p", g, u) + c
    np.testing.assert_allclose(q, basis(x, u) @ theta, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(form.values(u, Theta), basis(x, u) @ Theta, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(form.features(u), basis(x, u), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(QuadraticInU(form.H, form.g, form.c).values(u, theta),
                               basis(x, u) @ theta, rtol=1e-10, atol=1e-10)
    # unpenalised trends: the value part's, then the u part's times each u monomial
    free = QuadraticInControls(fine, 2, control_scale=UBOX, control_state_basis=coarse,
                               penalise_trend=False)
    S = fine.size
    assert free.unpenalised == (0, 1, 2) + tuple(S + s * 5 + c for s in range(3) for c in range(5))
    with pytest.raises(ValueError, match="^control_state_basis:"):
        QuadraticInControls(fine, 2, control_state_basis=GaussianGrid(([-1, -1], [1, 1]), 2))
    with pytest.raises(ValueError, match="^control_state_basis:"):
        QuadraticInControls(fine, 2, control_state_basis="grid")


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match="^points:"):
        GaussianGrid(BOX, 1)
    with pytest.raises(ValueError, match="^width:"):
        GaussianGrid(BOX, 3, width=0.0)
    with pytest.raises(ValueError, match="^scale:"):
        GaussianGrid(([0, 1], [0, 2]), 3)
    with pytest.raises(ValueError, match="^state_basis:"):
        QuadraticInControls("grid", 2)
    with pytest.raises(ValueError, match="^nu:"):
        QuadraticInControls(GaussianGrid(BOX, 3), 0)
    with pytest.raises(ValueError, match="^basis inputs:"):
        _basis()(np.zeros((3, 2)), np.zeros((3, 1)))


def test_exact_on_lqr_with_a_quadratic_state_basis():
    """psi = (1, q, qdot, q^2, q qdot, qdot^2) (x) (1, u, u^2) holds the LQR's Q exactly."""
    box = ([-3.5, -4.0], [3.5, 4.0])
    data = auxiliary_transitions(point_mass(mass=MASS), DT, 40, np.random.default_rng(4),
                                 state_box=box, control_box=([-6.0], [6.0]))
    basis = QuadraticInControls(Polynomial(2, 0, degree=2, scale=box), 1,
                                control_scale=([-6.0], [6.0]))
    oracle = ModelFreeOracle(data, quadratic_basis(), basis, START_STATES, HORIZON,
                             (-np.inf, np.inf), ridge=0.0, clip_values=False)
    for w in ((0.8, 0.2), (0.3, 0.7)):
        np.testing.assert_allclose(oracle(np.array(w)), riccati_values(np.array(w)), rtol=1e-8)


def test_lstd_matches_monte_carlo_on_the_wrist_for_a_near_optimal_policy():
    """On the wrist (eps 0.1, a 6 x 6 grid for both parts, uniform draws), the greedy policy
    costs within 15 % of the optimum (measured 11 %: -0.431 against DMS's -0.486), and its
    LSTDf value is within 2.5 % of its own Monte Carlo value (0.81 % at this seed, up to
    13.7 % over seeds 0-11), each feature within 0.2 of its range (measured 0.14, 0.005,
    0.09: accuracy is the worst, 0.094 against 0.024; the value error of issue 6)."""
    plant, basis = wrist(), hitting_basis(np.deg2rad(30.0), 0.01, 0.1)
    starts = np.array([[np.deg2rad(q), 0.0] for q in (-20, -10, 0, 10, 20)])
    rng = np.random.default_rng(0)
    data = auxiliary_transitions(plant, 0.02, 600, rng, state_box=([-1.6, -10.0], [1.0, 35.0]))
    vb = QuadraticInControls(GaussianGrid(([-1.6, -10.0], [1.0, 35.0]), 6), 2,
                             control_scale=plant.control_bounds)
    oracle = ModelFreeOracle(data, basis, vb, starts, 25, plant.control_bounds)
    w = np.array([0.5, 0.03, 0.47])
    v = oracle(w)
    step = plant.discretize(0.02).map(5)
    xs, us, x = [starts], [], starts
    for t in range(25):
        u = oracle.action(t, x)
        x = np.asarray(step(x.T, u.T)).T
        xs.append(x)
        us.append(u)
    mc = basis.evaluate(np.stack(xs, 1), np.stack(us, 1), 0.02).mean(axis=0)
    err = np.abs(v - mc) / basis.scales
    assert np.all(err < 0.2), (v, mc)
    # a pin on this seed, about 3x its error: the closed-form greedy step is smooth in the
    # data (perturbing it by 1e-13 to 1e-7 moves the error in the 7th digit)
    assert abs(w @ v - w @ mc) < 0.025 * abs(w @ mc), (v, mc)
    optimum = np.mean([solve_ilqg(OCP(plant, basis, w, x0, 0.02, 25)).features
                       for x0 in starts], axis=0)
    assert w @ mc <= 0.85 * (w @ optimum), (mc, optimum)  # costs are negative
    hit = np.rad2deg(xs[-1][:, 0])
    assert np.all(np.abs(hit - 30.0) < 10.0) and np.all(xs[-1][:, 1] > 15.0), xs[-1]


def test_factored_form_equals_the_full_tensors():
    rng = np.random.default_rng(5)
    basis = _basis(points=3)
    x, u = rng.uniform(*BOX, (15, 2)), rng.uniform(*UBOX, (15, 2))
    form = basis.u_quadratic_form(x)
    theta = rng.normal(size=basis.size)
    H, g, c = form.coefficients(theta)
    np.testing.assert_allclose(H, np.einsum("pfij,f->pij", form.H, theta), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(g, np.einsum("pfi,f->pi", form.g, theta), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(c, form.c @ theta, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(form.features(u), basis(x, u), rtol=1e-13, atol=1e-13)


def test_trend_columns_are_left_to_the_ridge_only_on_request():
    grid = GaussianGrid(BOX, 3)
    assert grid.trend == (0, 1, 2)
    assert QuadraticInControls(grid, 2).unpenalised == ()
    free = QuadraticInControls(grid, 2, penalise_trend=False).unpenalised
    assert free == tuple(range(18))            # (1, q, qdot) x the 6 control monomials
    rng = np.random.default_rng(6)
    x, u = rng.uniform(*BOX, (200, 2)), rng.uniform(0, 1, (200, 2))
    y = 5.0 + x[:, 0]                           # a pure trend: the ridge must not shrink it
    for penalise, tol in ((False, 1e-10), (True, None)):
        basis = QuadraticInControls(grid, 2, penalise_trend=penalise)
        fit = LSPIf(basis, x, u, x, x[:1], 1, (0, 1), ridge=0.5)
        err = np.max(np.abs(basis(x, u) @ fit.solve(y) - y))
        if tol is None:
            assert err > 1e-3
        else:
            assert err < tol


def test_greedy_values_without_features_equal_the_feature_products():
    # the closed form values actions through the factored form (no (P, size) features):
    # product forms (plain and Stacked state bases), the generic QuadraticInU and the
    # candidate search agree
    rng = np.random.default_rng(8)
    lap = GraphLaplacian(6, k=6, kernel_width=0.5, reference=40, rng=rng, scale=BOX)
    stacked = QuadraticInControls(Stacked(Polynomial(2, 0, degree=1, scale=BOX), lap), 2,
                                  control_scale=UBOX)
    x, u = rng.uniform(*BOX, (25, 2)), rng.uniform(*UBOX, (25, 2))
    lo, hi = np.array(UBOX[0]), np.array(UBOX[1])
    for basis in (_basis(points=3), stacked):
        theta = rng.normal(size=(basis.size, 3))
        for closed in (True, False):
            step = GreedyStep(basis, x, lo, hi, closed_form=closed, candidates=3, refine=0)
            np.testing.assert_allclose(step.values(u, theta), basis(x, u) @ theta,
                                       rtol=1e-11, atol=1e-11)
            np.testing.assert_allclose(step.values(u, theta[:, 0]), basis(x, u) @ theta[:, 0],
                                       rtol=1e-11, atol=1e-11)
        # the generic form from the full tensors, and a subset of the states
        form = basis.u_quadratic_form(x)
        generic = QuadraticInU(form.H, form.g, form.c)
        rows = np.arange(0, 25, 3)
        np.testing.assert_allclose(generic.values(u[rows], theta, rows),
                                   basis(x[rows], u[rows]) @ theta, rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(form.values(u[rows], theta, rows),
                                   basis(x[rows], u[rows]) @ theta, rtol=1e-11, atol=1e-11)
        a, phi, q = GreedyStep(basis, x, lo, hi)(theta[:, 0], features=False)
        assert phi is None
        np.testing.assert_allclose(basis(x, a) @ theta[:, 0], q, rtol=1e-10, atol=1e-10)


def test_lstd_through_the_factored_form_equals_the_stored_features():
    rng = np.random.default_rng(9)
    basis = _basis(points=3)
    x, u = rng.uniform(*BOX, (300, 2)), rng.uniform(*UBOX, (300, 2))
    x_next = x + 0.05 * rng.normal(size=x.shape)
    fit = LSPIf(basis, x, u, x_next, x[:4], 6, UBOX, ridge=1e-3)
    j, h = rng.uniform(size=300), rng.uniform(size=300)
    policy = fit.optimise(j, h)
    assert policy.next_features is None
    R, T = rng.uniform(size=(300, 2)), rng.uniform(size=(300, 2))
    values, theta = fit.evaluate(policy, R, T)
    stored = np.stack([basis(x_next, a) for a in policy.next_actions])
    policy.next_features = stored
    values2, theta2 = fit.evaluate(policy, R, T)
    np.testing.assert_allclose(values, values2, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(theta, theta2, rtol=1e-9, atol=1e-10)


def test_study_option_u_points_gives_the_u_terms_their_own_grid():
    from studies.mf_setup import model_free_oracle

    rng = np.random.default_rng(6)
    data = auxiliary_transitions(wrist(), 0.02, 300, rng, state_box=([-1.6, -10.0], [1.0, 35.0]))
    orc = model_free_oracle(data, hitting_basis(0.5, 0.01, 0.15), data.x[:2], 5,
                            {"basis": "quadratic_grid", "points": 5, "u_points": 3},
                            rng, control_box=([0, 0], [1, 1]))
    b = orc.value_basis
    assert b.state_basis.points == (5, 5) and b.control_state_basis.points == (3, 3)
    assert b.size == (3 + 25) + (3 + 9) * 5
    w = np.array([0.5, 0.03, 0.47])
    v = orc(w)
    assert v.shape == (3,) and np.all(np.isfinite(v))
    # unclipped (the study's default clips), LSTDf is linear in the cost: w.v is LSPIf's own
    # V_0 (measured 8.9e-16 relative; 2.2e-3 with the clip)
    plain = model_free_oracle(data, hitting_basis(0.5, 0.01, 0.15), data.x[:2], 5,
                              {"basis": "quadratic_grid", "points": 5, "u_points": 3,
                               "clip_values": False}, rng, control_box=([0, 0], [1, 1]))
    v_plain = plain(w)
    assert np.mean(plain.last.policy.start_values) == pytest.approx(w @ v_plain, rel=1e-12)
    # the greedy actions are the closed-form box QP's: inside the box
    acts = orc.last.policy.next_actions
    assert np.all((acts >= 0) & (acts <= 1))


def test_study_options_give_the_control_grid_its_own_width_and_trend():
    from studies.mf_setup import model_free_oracle
    data = auxiliary_transitions(wrist(), 0.02, 200, np.random.default_rng(3),
                                 state_box=([-1.0, -10.0], [1.0, 30.0]), design="halton")
    starts = np.zeros((2, 2))

    def basis(**extra):
        opts = {"basis": "quadratic_grid", "points": 5, "u_points": [3, 2], **extra}
        return model_free_oracle(data, hitting_basis(), starts, 5, opts,
                                 np.random.default_rng(0)).value_basis

    default, own = basis(), basis(u_width=1.5, u_linear=False)
    assert default.control_state_basis.width == 1.0 and default.control_state_basis.linear
    assert own.control_state_basis.width == 1.5 and not own.control_state_basis.linear
    assert own.state_basis.width == 1.0 and own.state_basis.linear  # the value grid unchanged
    # no linear terms: 2 fewer state functions, each times nu + nu (nu + 1) / 2 = 5 monomials
    assert default.size - own.size == 2 * 5
    with pytest.raises(ValueError, match="^model_free: unknown option"):
        basis(u_wdith=1.5)
    with pytest.raises(ValueError, match="^model_free: u_width and u_linear configure"):
        model_free_oracle(data, hitting_basis(), starts, 5,
                          {"basis": "quadratic_grid", "u_width": 1.5}, np.random.default_rng(0))
