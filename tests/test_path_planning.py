"""Planning on LSTD's predicted paths (mfal.path_planning) against Riccati, the recursion
it differentiates and rollouts."""

import numpy as np
import pytest
from lqr_reference import DT, MASS, START_STATES, input_matrix
from test_path_values import study_oracle

from mfal.bases import Polynomial
from mfal.lspi import LSPIf
from mfal.model_based_check import greedy_policy_check
from mfal.model_free import ModelFreeOracle
from mfal.path_planning import PathPlanner
from mfal.product_basis import GaussianGrid, QuadraticInControls
from models import point_mass
from ocp import quadratic_basis
from studies.auxiliary import auxiliary_transitions

STATE_BOX, U_BOX, HORIZON = ([-3.5, -4.0], [3.5, 4.0]), ([-15.0], [15.0]), 8
A = np.array([[1.0, DT], [0.0, 1.0]])


def riccati_plan(w, x0):
    """Optimal controls (K, N, 1) and features (K, 2) of ``w1 |x_N|^2 + w2 sum u^2 dt``."""
    b, P, gains = input_matrix(), w[0] * np.eye(2), []
    for _ in range(HORIZON):
        K = np.linalg.solve(w[1] * DT + b.T @ P @ b, b.T @ P @ A)
        P = A.T @ P @ A - A.T @ P @ b @ K
        gains.append(K)
    x, controls, effort = np.array(x0, float), [], np.zeros(len(x0))
    for K in gains[::-1]:
        u = -x @ K.T
        controls.append(u)
        effort += np.sum(u**2, axis=1) * DT
        x = x @ A.T + u @ b.T
    return np.stack(controls, 1), np.stack([np.sum(x**2, axis=1), effort], axis=1)


def lqr_oracle(**kw):
    data = auxiliary_transitions(point_mass(mass=MASS), DT, 60, np.random.default_rng(0),
                                 state_box=STATE_BOX, control_box=U_BOX)
    # psi holds 1 and x, so x' = A x + B u is in the span of psi (x) (1, u, u^2): exact
    basis = QuadraticInControls(GaussianGrid(STATE_BOX, 2), 1, control_scale=U_BOX)
    return ModelFreeOracle(data, quadratic_basis(), basis, START_STATES, HORIZON, U_BOX,
                           ridge=1e-12, **kw)


@pytest.mark.parametrize("w", [(0.8, 0.2), (0.3, 0.7)])
def test_plan_on_lqr_equals_riccati_and_its_rollout(w):
    oracle = lqr_oracle(evaluation="plan")
    v = oracle(w)
    controls, features = riccati_plan(np.array(w), START_STATES)
    assert np.abs(controls).max() < U_BOX[1][0]  # the box does not bind
    diag = oracle.last.diagnostics
    assert diag["plan_success"].all() and oracle.plan_failures == 0
    np.testing.assert_allclose(diag["planned_controls"], controls, rtol=1e-5, atol=1e-5)
    # the optimum's cost to 1e-8 (L-BFGS-B's tolerance), its features (first-order free) to 1e-6
    assert abs(np.dot(w, v) - np.dot(w, features.mean(axis=0))) < 1e-8 * np.dot(w, v)
    np.testing.assert_allclose(v, features.mean(axis=0), rtol=1e-6)
    # the plan rolled out open-loop on the plant: the prediction is exact
    check = greedy_policy_check(oracle, point_mass(mass=MASS), w)
    np.testing.assert_allclose(check.controls, controls, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(check.evaluation_error, 0.0, atol=1e-7)
    assert diag["planned_states"].shape == (len(START_STATES), HORIZON + 1, 2)


@pytest.mark.parametrize("separate", [False, True])
@pytest.mark.parametrize("whiten", [False, True])
def test_planners_path_is_the_recursion_on_the_features_themselves(separate, whiten):
    """The CasADi path against ``r_{t+1} = sum_m (r_t P)_m phi(xbar_m, u_{t+1})`` formed
    from the basis' own features, on a control box that is not [0, 1] and with whitened
    controls (the sensor study's)."""
    from mfal.channels import control_whitening

    rng = np.random.default_rng(3)
    lo, hi = np.array([-1.0, -5.0]), np.array([1.0, 5.0])
    u_box = (np.array([-2.0, 0.5]), np.array([3.0, 4.0]))
    x = lo + rng.random((120, 2)) * (hi - lo)
    u = u_box[0] + rng.random((120, 2)) * (u_box[1] - u_box[0])
    x_next = x + 0.02 * np.c_[x[:, 1], np.sin(x[:, 0]) + u[:, 0] - u[:, 1] ** 2]
    basis = QuadraticInControls(
        GaussianGrid((lo, hi), 3), 2, control_scale=u_box,
        control_state_basis=GaussianGrid((lo, hi), (2, 2)) if separate else None,
        control_map=control_whitening(u).control_map if whiten else None)
    starts = x[:2]
    lspi = LSPIf(basis, x, u, x_next, starts, 4, u_box, ridge=1e-3)
    planner = PathPlanner(lspi, quadratic_basis(), 0.02)
    controls = u_box[0] + rng.random((2, 4, 2)) * (u_box[1] - u_box[0])
    values, states, features = planner.predict(controls)
    P = lspi.evaluation_projections[0]
    for k in range(2):
        r = basis(starts[k][None], controls[k, :1])[0]
        for t in range(1, 5):
            np.testing.assert_allclose(features[k, t - 1], r, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(states[k, t], r @ P @ x_next, rtol=1e-10, atol=1e-12)
            if t < 4:
                r = (r @ P) @ basis(x_next, np.repeat(controls[k, t][None], len(x), axis=0))
    expected = quadratic_basis().evaluate(states, controls, 0.02)
    np.testing.assert_allclose(values, expected, rtol=1e-10)


def _two_control_planner(**kw):
    """A nonlinear plant with two controls on a box that is not [0, 1], separate u grid."""
    rng = np.random.default_rng(5)
    lo, hi = np.array([-1.0, -5.0]), np.array([1.0, 5.0])
    u_box = (np.array([-2.0, 0.5]), np.array([3.0, 4.0]))
    x = lo + rng.random((150, 2)) * (hi - lo)
    u = u_box[0] + rng.random((150, 2)) * (u_box[1] - u_box[0])
    x_next = x + 0.02 * np.c_[x[:, 1], np.sin(x[:, 0]) + u[:, 0] - 0.3 * u[:, 1] ** 2]
    basis = QuadraticInControls(GaussianGrid((lo, hi), 3), 2, control_scale=u_box,
                                control_state_basis=GaussianGrid((lo, hi), (2, 2)))
    lspi = LSPIf(basis, x, u, x_next, x[:3], 5, u_box, ridge=1e-3)
    from ocp import hitting_basis
    cost = hitting_basis(target=0.3, Z=0.01, eps=0.15)
    return PathPlanner(lspi, cost, 0.02, **kw), cost, rng


def test_the_planned_cost_and_its_gradient_are_those_of_the_predicted_path():
    """nu = 2: the objective L-BFGS-B sees is w . (the predicted path's features) plus the
    leverage penalty, and its AD gradient matches central differences."""
    planner, cost, rng = _two_control_planner(leverage_weight=0.2)
    lspi, w = planner.lspi, np.array([0.5, 0.1, 0.4])
    controls = lspi.lower + rng.random((3, 5, 2)) * (lspi.upper - lspi.lower)
    values, _, features = planner.predict(controls)
    for k, (x0, p, q) in enumerate(planner._starts):
        z = controls[k].ravel()
        f, g = (np.asarray(a, float).ravel() for a in planner._objective(z, w, x0, p, q))
        penalty = 0.2 * lspi.leverage(features[k]).mean()
        assert f[0] == pytest.approx(w @ values[k] + penalty, rel=1e-10, abs=1e-12)
        h = 1e-6
        fd = [(float(planner._objective(z + h * e, w, x0, p, q)[0])
               - float(planner._objective(z - h * e, w, x0, p, q)[0])) / (2 * h)
              for e in np.eye(z.size)]
        np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-7)


def test_each_start_begins_from_its_cheapest_guess_and_failures_are_reported():
    planner, _, rng = _two_control_planner(max_iterations=1)
    lspi, w = planner.lspi, np.array([0.5, 0.1, 0.4])
    guesses = lspi.lower + rng.random((2, 3, 5, 2)) * (lspi.upper - lspi.lower)
    values = np.stack([planner.predict(g)[0] @ w for g in guesses])   # (G, K)
    one_step = planner(w, guesses)
    assert not one_step.success.any() and (one_step.iterations == 1).all()
    # from the cheaper guess, one L-BFGS-B step ends below it
    assert np.all(one_step.values @ w <= values.min(axis=0) + 1e-12)
    full = PathPlanner(lspi, planner.cost_basis, 0.02)(w, guesses)
    assert full.success.all() and np.all(full.values @ w <= one_step.values @ w + 1e-12)


def test_a_call_can_set_its_own_iteration_limit_and_says_why_it_stopped():
    planner, _, rng = _two_control_planner()
    lspi, w = planner.lspi, np.array([0.5, 0.1, 0.4])
    guess = lspi.lower + rng.random((3, 5, 2)) * (lspi.upper - lspi.lower)
    short, full = planner(w, guess, 2), planner(w, guess)
    assert (short.status == 1).all() and (short.iterations == 2).all()
    assert not short.success.any() and full.success.all() and (full.status == 0).all()
    assert planner.max_iterations == 1000  # the call's limit is not kept
    assert np.all(full.values @ w <= short.values @ w + 1e-12)
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="^max_iterations: must be a positive integer"):
            planner(w, guess, bad)


def test_warm_calls_stop_at_their_budget_without_failing_and_cold_calls_converge():
    oracle = lqr_oracle(evaluation="plan", plan_warm_iterations=3)
    w = np.array([0.8, 0.2])
    v_cold = oracle(w)
    cold = oracle.last.diagnostics
    assert cold["plan_success"].all() and cold["plan_iterations"].max() > 1
    controls, features = riccati_plan(w, START_STATES)
    np.testing.assert_allclose(v_cold, features.mean(axis=0), rtol=1e-6)
    oracle((0.3, 0.7))  # warm: three L-BFGS-B steps per start from the last plan
    warm = oracle.last.diagnostics
    assert warm["plan_iterations"].max() == 3 and not warm["plan_success"].all()
    assert oracle.plan_failures == 0, "a warm call's budget is not a failure"
    assert oracle.plan_budget_stops == int(np.sum(warm["plan_iterations"] == 3))
    # the calls go on from each other's plans: back at w the cost falls call by call
    # (never above the last plan's) towards Riccati's (LQR, 3 iterations per call: 2e-5 of
    # the features after 30 calls)
    costs = [float(w @ oracle(w)) for _ in range(30)]
    assert np.all(np.diff(costs) <= 1e-12 * costs[0])
    np.testing.assert_allclose(oracle.last.values, features.mean(axis=0), rtol=1e-4)
    assert costs[-1] >= w @ v_cold - 1e-10  # the optimum's cost is the floor
    for bad, evaluation in ((0, "plan"), (True, "plan"), (2.0, "plan"), (10, "lstd")):
        with pytest.raises(ValueError, match="^plan_warm_iterations: a positive integer"):
            lqr_oracle(evaluation=evaluation, plan_warm_iterations=bad)


@pytest.mark.parametrize("gradient, counted", [(1.0, True), (0.0, False)])
def test_an_abnormal_stop_fails_a_warm_call_unless_the_point_is_stationary(monkeypatch,
                                                                           gradient, counted):
    import scipy.optimize

    oracle = lqr_oracle(evaluation="plan", plan_warm_iterations=3)
    oracle((0.8, 0.2))  # cold, converged
    real = scipy.optimize.minimize

    def abnormal(fun, x0, **kw):  # scipy's L-BFGS-B stopping in its line search
        res = real(fun, x0, **{**kw, "options": {**kw["options"], "maxiter": 1}})
        res.status, res.success, res.message = 2, False, "ABNORMAL: "
        res.jac = np.full_like(res.x, gradient)
        return res

    monkeypatch.setattr(scipy.optimize, "minimize", abnormal)
    oracle((0.3, 0.7))
    assert (oracle.last.diagnostics["plan_success"] == (not counted)).all()
    assert oracle.plan_failures == int(counted) and oracle.plan_budget_stops == 0


def test_the_check_plans_to_convergence_after_warm_calls_that_did_not():
    oracle = lqr_oracle(evaluation="plan", plan_warm_iterations=1)
    for w in ((0.5, 0.5), (0.3, 0.7)):
        oracle(w)
    assert oracle.plan_budget_stops > 0 and oracle.plan_failures == 0
    stops = oracle.plan_budget_stops
    check = greedy_policy_check(oracle, point_mass(mass=MASS), (0.8, 0.2))
    controls, _ = riccati_plan(np.array([0.8, 0.2]), START_STATES)
    np.testing.assert_allclose(check.controls, controls, rtol=1e-5, atol=1e-5)
    assert oracle.plan_budget_stops == stops


def test_the_plan_oracles_check_is_cold_and_leaves_the_oracle_as_it_was():
    oracle = lqr_oracle(evaluation="plan")
    oracle.planner.max_iterations = 1  # every call fails to converge
    oracle((0.8, 0.2))
    last, calls, failures = oracle.last, oracle.calls, oracle.plan_failures
    assert failures == 1 and not last.diagnostics["plan_success"].all()
    greedy_policy_check(oracle, point_mass(mass=MASS), (0.3, 0.7))
    assert (oracle.last, oracle.calls, oracle.plan_failures) == (last, calls, failures)


def test_plan_on_the_wrist_lowers_the_greedy_paths_cost_and_predicts_its_rollout():
    oracle, s, ve = study_oracle(0, evaluation="plan", evaluation_ridge=1e-4)
    greedy, _, _ = study_oracle(0, evaluation="path", evaluation_ridge=1e-4)
    w = np.asarray(s["true_weights"])
    v, v_greedy = oracle(w), greedy(w)
    # the greedy path is the plan's first guess, so planning can only lower the cost
    assert w @ v < w @ v_greedy - 1e-3
    diag = oracle.last.diagnostics
    assert diag["plan_success"].all()
    lo, hi = oracle.lspi.lower, oracle.lspi.upper
    assert np.all(diag["planned_controls"] >= lo) and np.all(diag["planned_controls"] <= hi)
    # seed 0: the prediction within 0.02 of the rollout, its value within 0.01 of the
    # expert's (the greedy path's: 0.05; LSTDf's: 0.18)
    from models import wrist
    check = greedy_policy_check(oracle, wrist(), w, expert_values=ve)
    assert np.abs(check.evaluation_error).max() < 0.02
    scales = oracle.cost_basis.scales
    assert np.mean(np.abs((v - ve) / scales)) < 0.01
    assert np.mean(np.abs((v_greedy - ve) / scales)) > 0.03


def test_leverage_weight_keeps_the_plan_nearer_the_data_at_a_price_in_cost():
    w = (0.8, 0.2)
    plain, held = lqr_oracle(evaluation="plan"), lqr_oracle(evaluation="plan",
                                                            plan_leverage_weight=0.5)
    v_plain, v_held = plain(w), held(w)
    lev = [o.lspi.leverage(_path_features(o)).mean() for o in (plain, held)]
    assert lev[1] < 0.9 * lev[0]
    assert np.dot(w, v_held) > np.dot(w, v_plain) + 1e-6  # Riccati's plan is the optimum


def _path_features(oracle):
    planner = oracle.planner
    return planner.predict(oracle.last.diagnostics["planned_controls"])[2].reshape(
        -1, oracle.lspi.basis.size)


def test_plan_refuses_bases_it_cannot_differentiate_and_bad_input():
    data = auxiliary_transitions(point_mass(mass=MASS), DT, 20, np.random.default_rng(0),
                                 state_box=STATE_BOX, control_box=U_BOX)
    poly = Polynomial(2, 1, degree=2, scale=([-3.5, -4.0, -15.0], [3.5, 4.0, 15.0]))
    with pytest.raises(ValueError, match="^value_basis: planning needs a QuadraticInControls"):
        ModelFreeOracle(data, quadratic_basis(), poly, START_STATES, 2, U_BOX,
                        evaluation="plan")
    with pytest.raises(ValueError, match="^evaluation: 'plan' predicts with one fit"):
        lqr_oracle(evaluation="plan", cross_fit=True)
    oracle = lqr_oracle(evaluation="plan")
    with pytest.raises(ValueError, match="^initial_controls: expected"):
        oracle.planner([0.5, 0.5], np.zeros((2, HORIZON, 1)))
    with pytest.raises(ValueError, match=r"^controls: expected \(7, 8, 1\) finite"):
        oracle.planner.predict(np.zeros((len(START_STATES), HORIZON + 1, 1)))
    for kw, field in (({"max_iterations": 0}, "max_iterations"), ({"tol": -1.0}, "tol"),
                      ({"max_iterations": True}, "max_iterations"), ({"tol": None}, "tol"),
                      ({"leverage_weight": -0.1}, "leverage_weight"),
                      ({"leverage_weight": "1"}, "leverage_weight")):
        with pytest.raises(ValueError, match=f"^{field}: must be"):
            PathPlanner(oracle.lspi, quadratic_basis(), DT, **kw)
    with pytest.raises(ValueError, match="^dt: must be positive"):
        PathPlanner(oracle.lspi, quadratic_basis(), 0.0)
    good = np.zeros((len(START_STATES), HORIZON, 1))
    with pytest.raises(ValueError, match="^initial_controls: contains NaN"):
        oracle.planner([0.5, 0.5], np.full_like(good, np.nan))
    with pytest.raises(ValueError, match="^initial_controls: expected shape"):
        oracle.planner([0.5, 0.5], good[None][:0])
    for w, message in (([0.5, np.nan], "contains NaN"), ([0.5], "basis 'quadratic' has 2"),
                       ([0.5, -0.1], "must be non-negative")):
        with pytest.raises(ValueError, match=f"^weights: .*{message}"):
            oracle.planner(w, good)
    # the box must be finite (the plan would run to the unbounded), and the plan searches it,
    # so a finite action set or a support radius would be ignored
    with pytest.raises(ValueError, match="^control_bounds: planning needs a finite box"):
        ModelFreeOracle(data, quadratic_basis(), lqr_oracle().value_basis, START_STATES,
                        HORIZON, (-np.inf, np.inf), evaluation="plan")
    for kw in ({"candidates": np.array([[-1.0], [1.0]])}, {"support_radius": 0.3}):
        with pytest.raises(ValueError, match="^evaluation: 'plan' optimises over the control box"):
            lqr_oracle(evaluation="plan", **kw)
