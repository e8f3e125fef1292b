"""The model-free oracle's options and data checks (a user review, 2026-12-17).

Cross-fitting split a scrambled Halton design into its two halves of ``q``; duplicated
samples passed under the graph Laplacian's rounding-level ridge; strings and bools were
read as options; weights off MWAL's simplex were valued.
"""

import re

import numpy as np
import pytest

from mfal.bases import GraphLaplacian, Polynomial, ValueBasis
from mfal.demonstrations import Transitions
from mfal.model_free import ModelFreeOracle
from models import point_mass
from ocp import quadratic_basis
from studies import lqr
from studies.auxiliary import auxiliary_transitions

S = lqr.SETTINGS  # the LQR study's task: its boxes and start states (the graph below: L = 125)
W = np.array([0.8, 0.2])
DT, HORIZON, STARTS, U_BOX = S["dt"], S["horizon"], np.array(S["starts"]), S["control_box"]
Z_BOX = lqr._z_box(S)


def halton(samples=300, seed=0, **kw):
    return auxiliary_transitions(point_mass(S["mass"]), DT, samples, np.random.default_rng(seed),
                                 state_box=S["state_box"], control_box=U_BOX, design="halton",
                                 **kw)


def laplacian(data, seed=0, **options):
    basis = GraphLaplacian(100, k=124, kernel_width=0.5, reference=125, constant=True,
                           rng=np.random.default_rng(seed), scale=lqr._z_box(S, 3.0))
    return ModelFreeOracle(data, quadratic_basis(), basis, STARTS, HORIZON, U_BOX,
                           **{"candidates": 41, "refine": 1, **options})


def poly(data, **options):
    return ModelFreeOracle(data, quadratic_basis(), Polynomial.paper_lqr(scale=Z_BOX),
                           STARTS, HORIZON, (-np.inf, np.inf), **options)


def riccati_values(w):
    return lqr.riccati_values(w, S)


def test_cross_fit_folds_each_cover_the_box_under_a_halton_design():
    data = halton()
    assert np.mean(data.x[0::2, 0] > 0) == 1.0  # the design alternates halves of q
    oracle = laplacian(data, cross_fit=True)
    fold = oracle.lspi.fold
    for f in (0, 1):
        assert 0.4 < np.mean(data.x[fold == f, 0] > 0) < 0.6
    assert abs(np.sum(fold) - len(fold) / 2) <= 1
    # even and odd rows gave (-15.7, 2.3) here, a negative sum of squares.  Measured
    # v / truth - 1 = (-0.107, +0.227); without cross-fitting (-0.092, +0.447), which the
    # control band (0.227 +- 0.1) refuses
    v, truth = oracle(W), riccati_values(W)
    assert np.all(v > 0)
    error = v / truth - 1
    assert np.all(np.abs(error - [-0.107, 0.227]) < [0.05, 0.1]), error
    np.testing.assert_array_equal(laplacian(data, cross_fit=True).lspi.fold, fold)  # seeded


def test_polynomial_cross_fit_stays_exact_with_the_new_folds():
    oracle = poly(halton(12, seed=4), cross_fit=True)
    np.testing.assert_allclose(oracle(W), riccati_values(W), rtol=1e-9)  # measured 5.4e-11


def test_duplicated_samples_are_refused_under_a_rounding_level_ridge():
    d = halton()
    dup = Transitions(*(np.repeat(a[:5], 60, axis=0) for a in (d.x, d.u, d.x_next)), DT)
    with pytest.raises(ValueError, match=r"singular .*features of rank 5 on the samples"):
        laplacian(dup)  # rank 5, 61 features: the oracle gave (-53.9, -0.18)
    oracle = laplacian(dup, ridge=1e-2)  # a real ridge is the user's choice; the values
    v = oracle(W)                        # are extrapolated, and the diagnostics say so
    assert v[0] < 0 and oracle.last.diagnostics["start_leverage"] > 10


def test_start_leverage_is_small_for_a_fit_inside_the_data():
    oracle = laplacian(halton(600, keep_next_in_box=True))
    oracle(W)
    assert 0 < oracle.last.diagnostics["start_leverage"] < 1
    phi = oracle.last.policy.start_features  # against the normal equations, solved anew
    A = oracle.lspi.Phi.T @ oracle.lspi.Phi
    ridge = oracle.lspi.ridge * np.trace(A) / A.shape[0]
    penalty = np.full(A.shape[0], ridge)
    penalty[list(oracle.value_basis.unpenalised)] = 0.0
    direct = np.einsum("pi,ip->p", phi, np.linalg.solve(A + np.diag(penalty), phi.T))
    np.testing.assert_allclose(oracle.lspi.leverage(phi), direct, rtol=1e-6)


@pytest.mark.parametrize("option, value, message", [
    ("ridge", True, "ridge: must be a number, got True"),
    ("ridge", "1e-3", "ridge: must be a number, got '1e-3'"),
    ("ridge", [1e-3], "ridge: must be a number, got [0.001]"),
    ("ridge", -1.0, "ridge: must be finite and >= 0, got -1.0"),
    ("evaluation_ridge", "x", "evaluation_ridge: must be a number, got 'x'"),
    ("support_radius", True, "support_radius: must be a number, got True"),
    ("support_radius", -5.0, "support_radius: must be positive and finite, got -5.0"),
    ("clip_values", "no", "clip_values: expected True or False, got 'no'"),
    ("cross_fit", "no", "cross_fit: expected True or False, got 'no'"),
])
def test_an_option_of_the_wrong_type_is_named(option, value, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        laplacian(halton(), **{option: value})


def test_support_radius_with_a_closed_form_greedy_step_is_refused_not_ignored():
    with pytest.raises(ValueError, match="support_radius: needs a candidate search, and this "
                                         "basis's greedy step is closed form"):
        poly(halton(12), support_radius=0.3)


class NaNBasis(ValueBasis):
    def __init__(self):
        super().__init__(3, Z_BOX)
        self.size = 4

    def _features(self, zs):
        out = np.hstack([np.ones((len(zs), 1)), zs])
        out[0, 1] = np.nan
        return out


def test_a_basis_with_non_finite_features_is_named():
    with pytest.raises(ValueError, match=r"basis: 1 non-finite feature value\(s\) on the samples"):
        ModelFreeOracle(halton(), quadratic_basis(), NaNBasis(), STARTS, HORIZON, U_BOX)


@pytest.mark.parametrize("weights, message", [
    ([-0.5, 1.5], "weights: must be non-negative and not all zero (MWAL's simplex), got "
                  "[-0.5, 1.5]"),
    ([0.0, 0.0], "weights: must be non-negative and not all zero"),
    (["0.8", "0.2"], "weights: must be numbers, got ['0.8', '0.2']"),
    ([True, False], "weights: must be numbers, got [True, False]"),
])
def test_the_oracle_refuses_weights_off_the_simplex(weights, message):
    oracle = poly(halton(12))
    with pytest.raises(ValueError, match=re.escape(message)):
        oracle(weights)
    np.testing.assert_allclose(oracle([8, 2]), oracle(W), rtol=1e-12)  # the scale is free


def test_a_holdout_dt_is_compared_up_to_rounding_and_a_mismatch_shows_both():
    data, held = halton(12), halton(20, seed=1)
    nudged = Transitions(held.x, held.u, held.x_next, DT + 1e-15)
    assert "td_error" in (lambda o: (o(W), o.last.diagnostics)[1])(poly(data, holdout=nudged))
    slow = Transitions(held.x, held.u, held.x_next, 2 * DT)
    with pytest.raises(ValueError, match=r"holdout: dt 0.04 differs from the transitions' 0.02"):
        poly(data, holdout=slow)
    with pytest.raises(TypeError, match=r"holdout: expected Transitions, got tuple"):
        poly(data, holdout=(held.x, held.u, held.x_next))


def test_keep_next_in_box_keeps_transitions_that_end_inside():
    data = halton(300, keep_next_in_box=True)
    lo, hi = (np.asarray(b) for b in S["state_box"])
    assert data.M == 300 and np.all((data.x_next >= lo) & (data.x_next <= hi))
    assert np.mean(np.any((halton(300).x_next < lo) | (halton(300).x_next > hi), axis=1)) > 0.05
    with pytest.raises(ValueError, match="keep_next_in_box: expected True or False, got 'yes'"):
        halton(10, keep_next_in_box="yes")


@pytest.mark.parametrize("options", [{"cross_fit": True}, {"evaluation_ridge": 1e-3}])
def test_start_leverage_is_the_largest_over_start_states_and_folds_for_lstdfs_ridge(options):
    oracle = laplacian(halton(600, keep_next_in_box=True), **options)
    oracle(W)
    phi, lspi = oracle.last.policy.start_features, oracle.lspi
    ridge = options.get("evaluation_ridge", lspi.ridge)
    direct = []
    for rows in lspi.fold_rows:
        P = lspi.Phi[rows]
        A = P.T @ P
        penalty = np.full(A.shape[0], ridge * np.trace(A) / A.shape[0])
        penalty[list(oracle.value_basis.unpenalised)] = 0.0
        direct.append(np.einsum("pi,ip->p", phi, np.linalg.solve(A + np.diag(penalty), phi.T)))
    direct = np.max(direct, axis=0)
    np.testing.assert_allclose(lspi.leverage(phi), direct, rtol=1e-6)
    assert oracle.last.diagnostics["start_leverage"] == pytest.approx(direct.max(), rel=1e-6)
    assert direct.max() > np.median(direct)  # the start states differ: a max, not a mean


def test_a_rank_deficient_fit_under_a_real_ridge_is_the_users_choice():
    d = halton()
    dup = Transitions(*(np.repeat(a[:5], 60, axis=0) for a in (d.x, d.u, d.x_next)), DT)
    oracle = laplacian(dup, ridge=1e-5)  # above the 1e-6 rounding level: accepted
    v = oracle(W)  # measured (-7.6, 0.21), start leverage 2.9e4: extrapolated, and it says so
    assert np.all(np.isfinite(v)) and oracle.last.diagnostics["start_leverage"] > 1e3
    with pytest.raises(ValueError, match="singular"):
        laplacian(dup, ridge=1e-7)


@pytest.mark.parametrize("option, value", [("ridge", 1e-8), ("evaluation_ridge", 1e-3)])
def test_a_numeric_0d_array_is_a_number(option, value):
    # the option is read (it moves v from the unridged one) and as the float would be
    data = halton(12)
    v = poly(data, **{option: np.array(value)})(W)
    np.testing.assert_allclose(v, poly(data, **{option: value})(W), rtol=1e-12)
    assert np.all(v != poly(data)(W))


def test_numeric_0d_arrays_are_numbers_for_mwal_and_the_graph():
    from mfal.mwal import mwal

    def graph(width):
        return GraphLaplacian(20, k=30, kernel_width=width, reference=50,
                              rng=np.random.default_rng(0), scale=Z_BOX)
    a, b = graph(np.array(0.5)), graph(0.5)
    np.testing.assert_array_equal(a.eigenvectors, b.eigenvectors)
    np.testing.assert_array_equal(a.mu, b.mu)

    def oracle(w):
        return -np.asarray(w) * [2.0, 1.0]
    ve = oracle([0.3, 0.7])
    for stop in ({"tol": 1e-6, "max_iterations": 100}, {"tol": 0.0, "max_iterations": 5}):
        arrays = {k: np.array(v) for k, v in stop.items()}
        result = mwal(oracle, ve, eta=np.array(0.5), **arrays)
        same = mwal(oracle, ve, eta=0.5, **stop)
        np.testing.assert_array_equal(result.weights, same.weights)
        assert result.iterations == same.iterations and result.status == same.status
    assert result.iterations == 5  # max_iterations read as 5
