"""The predicted-path evaluation (mfal.path_values) against Riccati, LSTDf and rollouts."""

import json

import numpy as np
import pytest
from lqr_reference import DT, HORIZON, MASS, START_STATES, riccati_values, rollout_features

from mfal.bases import Polynomial
from mfal.model_based_check import greedy_policy_check
from mfal.model_free import ModelFreeOracle
from mfal.path_values import path_values, predicted_paths
from models import point_mass, wrist
from ocp import quadratic_basis
from studies import wrist as wrist_study
from studies.auxiliary import auxiliary_transitions

STATE_BOX, U_BOX = ([-3.5, -4.0], [3.5, 4.0]), ([-6.0], [6.0])


def lqr_oracle(samples=20, **kw):
    data = auxiliary_transitions(point_mass(mass=MASS), DT, samples, np.random.default_rng(0),
                                 state_box=STATE_BOX, control_box=U_BOX)
    # every monomial of degree <= 2 in (x, u): x' = A x + B u is in its span, so is Q
    basis = Polynomial(2, 1, degree=2, scale=([-3.5, -4.0, -6.0], [3.5, 4.0, 6.0]))
    return ModelFreeOracle(data, quadratic_basis(), basis, START_STATES, HORIZON,
                           (-np.inf, np.inf), **kw)


@pytest.mark.parametrize("w", [(0.8, 0.2), (0.3, 0.7)])
def test_path_values_on_lqr_equal_riccati_and_the_rollout(w):
    oracle = lqr_oracle(evaluation="path")
    v = oracle(w)
    # an exact basis: the predicted path is the greedy (Riccati) policy's own
    np.testing.assert_allclose(v, riccati_values(np.array(w)), rtol=1e-8)
    states = oracle.last.diagnostics["predicted_states"]
    assert states.shape == (len(START_STATES), HORIZON + 1, 2)
    mc = rollout_features(START_STATES, lambda t, x: oracle.action(t, x)).mean(axis=0)
    np.testing.assert_allclose(v, mc, rtol=1e-8)


def study_oracle(seed: int, **options):
    s = json.loads(json.dumps(wrist_study.SETTINGS))
    _, ve = wrist_study.demonstrations(json.dumps(s, sort_keys=True))
    oracle, _ = wrist_study.model_free_setup(s, np.random.default_rng(seed),
                                             {**s["model_free"], **options})
    return oracle, s, ve


def test_predicted_path_is_lstdf_of_its_own_open_loop_actions():
    """x_hat_N from the forward recursion equals LSTDf's backward pass for the terminal cost
    x (each coordinate) under the path's actions held open-loop, start by start."""
    # LSTD's own ridge, not the policy's: a prediction with the wrong projection fails here
    oracle, s, _ = study_oracle(0, evaluation="path", evaluation_ridge=1e-4)
    oracle(s["true_weights"])
    lspi, policy = oracle.lspi, oracle.last.policy
    paths = predicted_paths(lspi, policy)
    assert paths.values is None and paths.features.shape == (5, oracle.horizon, lspi.basis.size)
    M, nx = lspi.x.shape
    lspi.clip_values = False  # the recursion has no clip
    for k in range(len(lspi.start_states)):
        fixed = lspi.fixed_policy(
            lambda t, x, k=k: np.repeat(paths.controls[k, t][None], len(x), axis=0))
        lstd, _ = lspi.evaluate(fixed, np.zeros((M, nx)), lspi.x_next)
        np.testing.assert_allclose(lstd[k], paths.states[k, -1], rtol=1e-9, atol=1e-9)
    # the start state's leverage is the path's first
    diag = oracle.last.diagnostics
    assert diag["path_leverage"] >= diag["start_leverage"] > 0


def test_path_evaluation_is_accurate_on_the_wrist_where_lstdf_is_not():
    """Issue 6's diagnostic at w* (seed 0): LSTDf's values of the greedy policy are
    pessimistic by 0.21 / 0.06 / 0.17 of the features' ranges against its rollout on the
    true wrist; the predicted path's by -0.023 / -0.009 / +0.007 (measured).  The policy,
    and so its gap to the expert, is the same."""
    lstd, s, ve = study_oracle(0)
    path, _, _ = study_oracle(0, evaluation="path", evaluation_ridge=1e-4)
    checks = [greedy_policy_check(o, wrist(), s["true_weights"], expert_values=ve)
              for o in (lstd, path)]
    assert np.min(checks[0].evaluation_error[[0, 2]]) > 0.15
    assert np.max(np.abs(checks[1].evaluation_error)) < 0.04
    np.testing.assert_allclose(checks[0].policy_gap, checks[1].policy_gap, atol=1e-12)
    path(s["true_weights"])  # the predicted path follows the true one
    error = np.abs(path.last.diagnostics["predicted_states"] - checks[1].states).max(axis=(0, 1))
    assert error[0] < np.deg2rad(3.0) and error[1] < 1.5


def test_path_values_returns_per_start_features_and_refuses_bad_input():
    oracle = lqr_oracle()
    oracle((0.5, 0.5))
    paths = path_values(oracle.lspi, oracle.last.policy, quadratic_basis(), DT)
    K = len(START_STATES)
    assert paths.values.shape == (K, 2) and paths.controls.shape == (K, HORIZON, 1)
    with pytest.raises(TypeError, match="^cost_basis: expected CostBasis"):
        path_values(oracle.lspi, oracle.last.policy, "accuracy", DT)
    with pytest.raises(ValueError, match="^evaluation: expected one of lstd, path, plan, got 'mc'"):
        lqr_oracle(evaluation="mc")
    with pytest.raises(ValueError,
                       match="^evaluation: expected one of lstd, path, plan, got array"):
        lqr_oracle(evaluation=np.array(["path", "lstd"]))
    with pytest.raises(ValueError, match="^evaluation: 'path' predicts with one fit"):
        lqr_oracle(evaluation="path", cross_fit=True)
    with pytest.raises(ValueError, match="^cross_fit: expected True or False"):
        lqr_oracle(evaluation="path", cross_fit="yes")


@pytest.mark.parametrize("separate", [False, True])
@pytest.mark.parametrize("whiten", [False, True])
def test_averaged_features_equal_the_weighted_sum_of_features(separate, whiten):
    """The recursion's shortcut against the features themselves, on a control box that is
    not [0, 1] (the wrist's is) and with whitened controls (the sensor study's)."""
    from mfal.channels import control_whitening
    from mfal.product_basis import GaussianGrid, QuadraticInControls

    rng = np.random.default_rng(3)
    lo, hi = np.array([-1.0, -5.0]), np.array([1.0, 5.0])
    x = lo + rng.random((40, 2)) * (hi - lo)
    u_box = (np.array([-2.0, 0.5]), np.array([3.0, 4.0]))
    recorded = u_box[0] + rng.random((200, 2)) * (u_box[1] - u_box[0])
    basis = QuadraticInControls(
        GaussianGrid((lo, hi), 4), 2, control_scale=u_box,
        control_state_basis=GaussianGrid((lo, hi), (3, 2)) if separate else None,
        control_map=control_whitening(recorded).control_map if whiten else None)
    form = basis.u_quadratic_form(x)
    weights, u = rng.standard_normal((3, 40)), recorded[:3]
    direct = np.stack([w @ basis(x, np.repeat(uk[None], 40, axis=0))
                       for w, uk in zip(weights, u)])
    np.testing.assert_allclose(form.averaged_features(weights, u), direct, rtol=1e-12,
                               atol=1e-12)


def test_evaluation_check_estimates_lstdf_error_without_a_model():
    """LSTDf minus the predicted path, from data alone, against LSTDf minus the rollout on
    the true wrist (seeds 0-2 at w*; over 20 draws the two correlate 0.98 / 0.94 / 0.999 per
    feature, measured): within 0.023 of each other here, where LSTDf errs by up to 0.21."""
    from mfal.evaluation_check import evaluation_check

    for seed in range(3):
        oracle, s, ve = study_oracle(seed)
        check = greedy_policy_check(oracle, wrist(), s["true_weights"], expert_values=ve)
        calls, last = oracle.calls, oracle.last
        estimate = evaluation_check(oracle, s["true_weights"])
        assert (oracle.calls, oracle.last) == (calls, last)
        np.testing.assert_allclose(estimate.lstd, check.estimated, rtol=1e-12)
        np.testing.assert_allclose(estimate.difference, check.evaluation_error, atol=0.035)
        assert 0 < estimate.path_leverage < 1  # measured 0.39 at seed 0: on the data
        if seed == 0:
            assert np.min(estimate.difference[[0, 2]]) > 0.15
            # the results print their feature vectors, not every path's arrays
            assert "states" not in repr(check) and "evaluation_error=" in repr(check)
            assert "paths" not in repr(estimate) and len(repr(estimate)) < 400
    with pytest.raises(TypeError, match="^oracle: expected a ModelFreeOracle"):
        evaluation_check("oracle", s["true_weights"])
    with pytest.raises(ValueError, match="^path_ridge"):
        evaluation_check(oracle, s["true_weights"], path_ridge=-1.0)
    with pytest.raises(ValueError, match="^oracle: the predicted path uses one fit"):
        evaluation_check(lqr_oracle(cross_fit=True), (0.5, 0.5))


def test_projection_at_another_ridge_is_lstds_at_that_ridge():
    oracle = lqr_oracle(ridge=1e-3, evaluation_ridge=1e-5)
    np.testing.assert_allclose(oracle.lspi.projection(1e-5), oracle.lspi.evaluation_projections[0],
                               rtol=1e-12)
    oracle((0.5, 0.5))
    with pytest.raises(ValueError, match="^projection: expected shape"):
        predicted_paths(oracle.lspi, oracle.last.policy, np.eye(3))
