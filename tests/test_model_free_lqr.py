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
    options = {"candidates": 41, "refine": 1, **options}  # greedy search: LSPIf only
    return ModelFreeOracle(data, quadratic_basis(), basis, START_STATES, HORIZON, U_BOX,
                           **options)


@pytest.mark.parametrize("w", [(0.8, 0.2), (0.5, 0.5), (0.3, 0.7), (0.95, 0.05)])
@pytest.mark.parametrize("seed", [0, 1])
def test_polynomial_six_samples_equal_riccati(w, seed):
    oracle = poly_oracle(seed)
    v = oracle(w)
    # an exact basis: measured at most 3.0e-11 relative over these cases
    np.testing.assert_allclose(v, riccati_values(np.array(w)), rtol=1e-9, atol=0)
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


LSTD_SEEDS = range(60)


def test_laplacian_lstd_of_fixed_policy_matches_monte_carlo():
    # LSTDf of the Riccati policy from 900 samples with 61 graph features, against its
    # exact rollouts (values 3.95 state, 0.101 control), over 60 draws of the samples and
    # the 125 nodes.  Pooled over 720 draws (a review, seed blocks of 60) the relative
    # errors are state -0.038 and control -0.19 (std 0.18 and 0.20 per draw): both
    # values are biased low, the projection error of this basis, not noise (20 node draws
    # at 5000 samples instead of 900: the control error changes by +0.02 +- 0.03).  Block
    # means ranged -0.103..+0.003 (state) and -0.234..-0.135 (control); the bounds are the
    # pooled means +- 3.5 standard errors of a 60-draw mean (0.08).  Inflating the running
    # cost by 15 % moves the control mean by +0.11 and fails.  Worst single draw seen:
    # 0.99.  Plain LSTDf: the clipping safeguard (on by default for this basis) moves the
    # control value by up to 35 %.
    gains = riccati_gains(np.array([0.8, 0.2]))
    mc = riccati_values(np.array([0.8, 0.2]))
    errors = []
    for seed in LSTD_SEEDS:  # no greedy search needed for a fixed policy: 2 candidates
        oracle = laplacian_oracle(seed, clip_values=False, candidates=2, refine=0)
        policy = oracle.lspi.fixed_policy(lambda t, x: -x @ gains[t].T)
        values, _ = oracle.lspi.evaluate(policy, oracle.running_costs, oracle.terminal_costs)
        errors.append(values.mean(axis=0) / mc - 1.0)
    state, control = np.mean(errors, axis=0)
    assert -0.12 < state < 0.04, state
    assert -0.27 < control < -0.11, control
    assert np.max(np.abs(errors)) < 1.5, np.max(np.abs(errors), axis=0)


@pytest.fixture(scope="module")
def greedy_laplacian_runs():
    """Seeds 0-9 of the greedy oracle at w = (0.8, 0.2): (w.v, w.mc of its rollouts)."""
    w, runs = np.array([0.8, 0.2]), []
    for seed in range(10):
        oracle = laplacian_oracle(seed)
        v = oracle(w)
        mc = rollout_features(START_STATES, oracle.action).mean(axis=0)
        runs.append((w @ v, w @ mc))
    return np.array(runs)


def test_laplacian_greedy_values_are_optimistic_against_monte_carlo(greedy_laplacian_runs):
    # The greedy argmin over a fitted Q picks its negative errors: LSTDf of the greedy
    # policy underestimates the cost that rolling that policy out on the plant incurs.
    # Measured w.v / w.mc over seeds 0-9: 0.18 to 0.46, mean 0.37 (seed 0: 1.38 / 3.54).
    predicted, actual = greedy_laplacian_runs.T
    assert np.all(predicted < actual)
    ratio = predicted / actual
    assert np.all(ratio > 0.1) and np.mean(ratio) > 0.2, ratio


def test_laplacian_greedy_policy_is_near_optimal(greedy_laplacian_runs):
    # Its true cost against the Riccati optimum 3.178, measured over seeds 0-9: 1.081 to
    # 1.190 times it, mean 1.121.  Bounds: about 1.7-1.8x the measured excess.  Over two
    # steps of 0.02 s control barely matters: u = 0 costs 1.007 times the optimum, so this
    # cannot show that the policy beats doing nothing (it does not); it does catch a
    # reversed (1.47) or doubled (1.41) Riccati gain.
    w = np.array([0.8, 0.2])
    optimum = w @ riccati_values(w)
    quality = greedy_laplacian_runs[:, 1] / optimum
    assert np.all(quality >= 1.0 - 1e-12)  # no policy beats the optimum
    assert np.all(quality < 1.35) and np.mean(quality) < 1.2, quality


def test_holdout_td_error_is_zero_for_exact_basis():
    held = auxiliary_transitions(point_mass(mass=MASS), DT, 50, np.random.default_rng(9),
                                 state_box=STATE_BOX, control_box=U_BOX)
    exact = poly_oracle(holdout=held)
    exact((0.8, 0.2))
    assert exact.last.diagnostics["td_error"] < 1e-9
    assert 1 < exact.last.diagnostics["condition_number"] < 1e8


def test_cross_fitted_polynomial_is_still_exact():
    # two folds of 6 samples each represent Q exactly: double estimation changes nothing
    # (measured 4.2e-11 relative)
    oracle = poly_oracle(seed=4, samples=12, cross_fit=True)
    np.testing.assert_allclose(oracle((0.7, 0.3)), riccati_values(np.array([0.7, 0.3])),
                               rtol=1e-9)
