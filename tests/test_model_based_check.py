"""greedy_policy_check: the model-free oracle's greedy policy rolled out on a model."""

import json

import casadi as ca
import numpy as np
import pytest

from mfal import ModelFreeOracle
from mfal.bases import Polynomial
from mfal.model_based_check import RolloutDiverged, greedy_policy_check
from models import Plant, point_mass, wrist
from ocp import OCP, quadratic_basis
from studies import lqr
from studies.auxiliary import auxiliary_transitions

S = lqr.SETTINGS
W = np.array([0.8, 0.2])


def _lqr_oracle(samples=6, seed=0):
    """The LQR study's mf_poly oracle: its six monomials are exact for this plant."""
    demos, _ = lqr._demonstrations(json.dumps(S, sort_keys=True))
    data = auxiliary_transitions(point_mass(S["mass"]), S["dt"], samples,
                                 np.random.default_rng(seed), state_box=S["state_box"],
                                 control_box=S["control_box"])
    return ModelFreeOracle(data, quadratic_basis(), Polynomial.paper_lqr(scale=lqr._z_box(S)),
                           demos.start_states, S["horizon"], (-np.inf, np.inf))


def test_an_exact_basis_values_its_policy_as_the_riccati_solution():
    oracle = _lqr_oracle()
    check = greedy_policy_check(oracle, point_mass(S["mass"]), W,
                                expert_values=lqr.riccati_values(W))
    riccati = lqr.riccati_values(W)
    np.testing.assert_allclose(check.rolled_out, riccati, rtol=1e-7)
    np.testing.assert_allclose(check.estimated, riccati, rtol=1e-7)
    assert np.max(np.abs(check.evaluation_error)) < 1e-7
    assert np.max(np.abs(check.policy_gap)) < 1e-7
    np.testing.assert_array_equal(check.weights, W)
    assert check.states.shape == (7, S["horizon"] + 1, 2)
    assert check.controls.shape == (7, S["horizon"], 1)


def test_the_rollout_is_the_plants_own_and_its_features_the_cost_basis():
    """Each start's states are the OCP rollout of the controls the policy took, and the
    features are the cost basis' of that trajectory: nothing is recomputed differently."""
    oracle = _lqr_oracle(samples=12, seed=3)
    plant = point_mass(S["mass"])
    check = greedy_policy_check(oracle, plant, [0.5, 0.5])
    for k, x0 in enumerate(oracle.start_states):
        problem = OCP(plant, quadratic_basis(), [0.5, 0.5], x0, S["dt"], S["horizon"])
        np.testing.assert_allclose(check.states[k], problem.rollout(check.controls[k]),
                                   rtol=1e-12, atol=1e-12)
    xi = quadratic_basis().evaluate(check.states, check.controls, S["dt"])
    np.testing.assert_allclose(check.rolled_out, xi.mean(axis=0), rtol=1e-12)
    assert check.policy_gap is None


def test_a_wrong_model_shows_as_an_evaluation_error():
    """LSTDf learnt the true plant's values; rolled out on one with 0.8 x the input gain the
    same policy's features differ, and the check reports that difference."""
    oracle = _lqr_oracle()
    right = greedy_policy_check(oracle, point_mass(S["mass"]), W)
    wrong = greedy_policy_check(oracle, point_mass(S["mass"], 0.8), W)
    assert np.max(np.abs(right.evaluation_error)) < 1e-10
    # with 0.8 x the gain the final state stays further from the origin (-0.45 of its range)
    # and the control feature moves by +0.11 (measured)
    assert wrong.evaluation_error[0] < -0.4 and 0.05 < wrong.evaluation_error[1] < 0.2


def test_bad_inputs_are_named():
    oracle = _lqr_oracle()
    with pytest.raises(ValueError, match="^plant: has nx = 2, nu = 2, but the oracle's "
                                         "transitions have nx = 2, nu = 1"):
        greedy_policy_check(oracle, wrist(), W)
    with pytest.raises(ValueError, match="^expert_values: expected 2 finite values"):
        greedy_policy_check(oracle, point_mass(S["mass"]), W, expert_values=[1.0, np.nan])
    with pytest.raises(TypeError, match="^oracle: expected a ModelFreeOracle"):
        greedy_policy_check(lambda w: w, point_mass(S["mass"]), W)
    with pytest.raises(TypeError, match="^plant: expected a Plant"):
        greedy_policy_check(oracle, "point_mass", W)
    with pytest.raises(ValueError, match="^weights: must be non-negative"):
        greedy_policy_check(oracle, point_mass(S["mass"]), [-1.0, 2.0])
    # a bad integrator is refused by this function's name, before the oracle's LSPIf runs
    # (the call count is restored either way, so count the fits themselves)
    fits = []
    optimise = oracle.lspi.optimise
    oracle.lspi.optimise = lambda *a, **k: fits.append(1) or optimise(*a, **k)
    with pytest.raises(ValueError, match="^integrator: expected 'rk4' or 'euler', got 'rk5'"):
        greedy_policy_check(oracle, point_mass(S["mass"]), W, integrator="rk5")
    assert fits == []
    greedy_policy_check(oracle, point_mass(S["mass"]), W)
    assert fits == [1]


def test_the_oracle_is_left_as_it_was_and_weights_are_kept_as_given():
    """After MWAL, ``oracle.last`` is its last iterate's record: the check must not replace
    it, and weights of another scale give the same policy (the record keeps them as given)."""
    oracle = _lqr_oracle()
    oracle([0.3, 0.7])
    before = oracle.last
    check = greedy_policy_check(oracle, point_mass(S["mass"]), 2 * W)
    assert oracle.last is before and oracle.calls == 1
    np.testing.assert_array_equal(check.weights, 2 * W)
    same = greedy_policy_check(oracle, point_mass(S["mass"]), W)
    np.testing.assert_allclose(check.controls, same.controls, rtol=1e-12, atol=1e-14)


def test_a_diverging_rollout_is_reported_with_its_step():
    q, qdot, f = ca.SX.sym("q"), ca.SX.sym("qdot"), ca.SX.sym("f")
    blowup = Plant("blowup", ca.vertcat(q, qdot), f, ca.vertcat(qdot, 1e308 * (2 + q ** 2)),
                   (-1.0, 1.0))
    with pytest.raises(RolloutDiverged, match=r"^plant: the rollout of the oracle's policy left "
                                              r"the finite states at step 1 of 2"):
        greedy_policy_check(_lqr_oracle(), blowup, W)
