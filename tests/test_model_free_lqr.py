"""Model-free oracle on the paper's LQR case against the Riccati solution and Monte Carlo."""

import numpy as np
import pytest
from lqr_reference import (
    DT,
    HORIZON,
    MASS,
    START_STATES,
    riccati_gains,
    riccati_values,
    rollout_features,
)

from mfal.bases import GraphLaplacian, Polynomial
from mfal.model_free import ModelFreeOracle
from models import point_mass
from ocp import quadratic_basis
from studies.auxiliary import auxiliary_transitions

STATE_BOX = ([-3.5, -4.0], [3.5, 4.0])
U_BOX = ([-6.0], [6.0])
Z_BOX = ([-3.5, -4.0, -6.0], [3.5, 4.0, 6.0])


def poly_oracle(seed=0, samples=6, **kw):
    data = auxiliary_transitions(point_mass(mass=MASS), DT, samples, np.random.default_rng(seed),
                                 state_box=STATE_BOX, control_box=U_BOX)
    basis = Polynomial.paper_lqr(scale=Z_BOX)
    return ModelFreeOracle(data, quadratic_basis(), basis, START_STATES, HORIZON,
                           (-np.inf, np.inf), **kw)


def laplacian_oracle(seed=0, samples=900, **options):
    rng = np.random.default_rng(seed)
    data = auxiliary_transitions(point_mass(mass=MASS), DT, samples, rng,
                                 state_box=STATE_BOX, control_box=U_BOX)
    basis = GraphLaplacian(60, k=30, kernel_width=0.6, reference=125, rng=rng, scale=Z_BOX,
                           constant=True)
    return ModelFreeOracle(data, quadratic_basis(), basis, START_STATES, HORIZON, U_BOX,
                           candidates=41, refine=1, **options)


@pytest.mark.parametrize("w", [(0.8, 0.2), (0.5, 0.5), (0.3, 0.7), (0.95, 0.05)])
@pytest.mark.parametrize("seed", [0, 1])
def test_polynomial_six_samples_equal_riccati(w, seed):
    oracle = poly_oracle(seed)
    v = oracle(w)
    np.testing.assert_allclose(v, riccati_values(np.array(w)), rtol=1e-6, atol=0)
    assert oracle.last.diagnostics["fit_residual"] < 1e-10


def test_lspi_value_is_weighted_lstd_values():
    # LSPIf's own V_0 under w equals w . (LSTDf values of its greedy policy): linearity
    oracle = poly_oracle()
    w = np.array([0.8, 0.2])
    v = oracle(w)
    assert np.mean(oracle.last.policy.start_values) == pytest.approx(w @ v, rel=1e-12)


def test_polynomial_lstd_matches_monte_carlo_of_greedy_policy():
    oracle = poly_oracle(seed=3)
    v = oracle((0.6, 0.4))
    mc = rollout_features(START_STATES, lambda t, x: oracle.action(t, x)).mean(axis=0)
    np.testing.assert_allclose(v, mc, rtol=1e-8)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_laplacian_lstd_of_fixed_policy_matches_monte_carlo(seed):
    # LSTDf of the Riccati policy from 900 samples with 61 graph features, against
    # its exact rollouts; over 6 seeds the error is 0.18 +- 0.35 (state, value 3.95)
    # and -0.02 +- 0.015 (control, value 0.10): no bias, ~9% scatter.  Plain LSTDf: the
    # clipping safeguard (on by default for this basis) moves the control value by up to 35%.
    oracle = laplacian_oracle(seed, clip_values=False)
    gains = riccati_gains(np.array([0.8, 0.2]))
    policy = oracle.lspi.fixed_policy(lambda t, x: -x @ gains[t].T)
    values, _ = oracle.lspi.evaluate(policy, oracle.running_costs, oracle.terminal_costs)
    mc = riccati_values(np.array([0.8, 0.2]))
    np.testing.assert_allclose(values.mean(axis=0), mc, rtol=0.25)


def test_laplacian_greedy_values_are_optimistic_against_monte_carlo():
    # The greedy argmin over a fitted Q picks its negative errors: LSTDf of the greedy
    # policy underestimates the cost that rolling that policy out on the plant incurs.
    oracle = laplacian_oracle()
    v = oracle((0.8, 0.2))
    mc = rollout_features(START_STATES, lambda t, x: oracle.action(t, x)).mean(axis=0)
    w = np.array([0.8, 0.2])
    assert w @ v < w @ mc
    assert w @ mc >= w @ riccati_values(w) - 1e-12  # no policy beats the optimum


def test_holdout_td_error_is_zero_for_exact_basis():
    held = auxiliary_transitions(point_mass(mass=MASS), DT, 50, np.random.default_rng(9),
                                 state_box=STATE_BOX, control_box=U_BOX)
    exact = poly_oracle(holdout=held)
    exact((0.8, 0.2))
    assert exact.last.diagnostics["td_error"] < 1e-9
    assert 1 < exact.last.diagnostics["condition_number"] < 1e8


def test_cross_fitted_polynomial_is_still_exact():
    # two folds of 6 samples each represent Q exactly: double estimation changes nothing
    oracle = poly_oracle(seed=4, samples=12, cross_fit=True)
    np.testing.assert_allclose(oracle((0.7, 0.3)), riccati_values(np.array([0.7, 0.3])),
                               rtol=1e-6)
