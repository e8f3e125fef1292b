"""The model-free core on a user's own data and basis: edge cases and refusals by name."""

import numpy as np
import pytest

from mfal import Transitions
from mfal.bases import Polynomial, Stacked
from mfal.channels import control_whitening
from mfal.lspi import GreedyStep, LSPIf, box_qp_argmin
from mfal.model_free import ModelFreeOracle
from mfal.product_basis import GaussianGrid, QuadraticInControls
from ocp import quadratic_basis

INF = np.full(2, np.inf)


def test_a_flat_direction_with_unbounded_controls_has_a_minimum():
    # u1^2 + 1 is bounded below with u2 free; the face enumeration had no candidate
    u, q = box_qp_argmin(np.diag([1.0, 0.0])[None], np.zeros((1, 2)), np.ones(1), -INF, INF)
    assert np.allclose(u, 0.0) and np.allclose(q, 1.0)
    with pytest.raises(ValueError, match="unbounded below"):  # a slope along the flat one
        box_qp_argmin(np.diag([1.0, 0.0])[None], np.array([[0.0, 1.0]]), np.ones(1), -INF, INF)


def test_two_channels_of_one_actuator_learn_with_unbounded_controls():
    # whitening keeps one component of two channels that see one actuator: the fitted
    # quadratic is flat along the other, which the greedy step must accept
    rng = np.random.default_rng(0)
    x, a = rng.uniform(-1, 1, (100, 2)), rng.uniform(-1, 1, (100, 1))
    x_next = x @ np.array([[1, 0.1], [-0.2, 0.95]]).T + 0.1 * np.c_[0 * a, a]
    j, h = np.sum(x ** 2, 1) + 0.05 * a[:, 0] ** 2, np.sum(x_next ** 2, 1)

    def start_values(u):
        basis = QuadraticInControls(Polynomial(2, 0, degree=2), u.shape[1],
                                    control_map=control_whitening(u).control_map)
        lspi = LSPIf(basis, x, u, x_next, x[:3], 3, (-np.inf, np.inf), ridge=0,
                     clip_values=False)
        return lspi.optimise(j, h).start_values

    np.testing.assert_allclose(start_values(a @ [[1.0, 2.0]]), start_values(a), rtol=1e-8)


def test_a_non_symmetric_hessian_is_read_by_its_symmetric_part():
    H = np.array([[[2.0, 3, 0], [-3, 1, 0], [0, 0, 1]]])
    g, c, lo, hi = np.array([[1.0, -1, 0.5]]), np.zeros(1), -np.ones(3), np.ones(3)
    u, q = box_qp_argmin(H, g, c, lo, hi)
    u_s, q_s = box_qp_argmin(0.5 * (H + H.transpose(0, 2, 1)), g, c, lo, hi)
    # the symmetric part diag(2, 1, 1) with g = (1, -1, 0.5): interior minimiser
    # u_i = -g_i / (2 H_ii) = (-1/4, 1/2, -1/4), value -sum g_i^2 / (4 H_ii) = -7/16
    np.testing.assert_allclose(u, [[-0.25, 0.5, -0.25]], rtol=0, atol=1e-12)
    np.testing.assert_allclose(q, [-0.4375], rtol=1e-12, atol=0)
    np.testing.assert_allclose(u, u_s, rtol=0, atol=1e-12)
    np.testing.assert_allclose(q, q_s, rtol=1e-12, atol=0)


@pytest.mark.parametrize("lo, hi", [(1.0, -1.0), (np.nan, 1.0)])
def test_greedy_steps_refuse_a_bad_box(lo, hi):
    with pytest.raises(ValueError, match="control_bounds: need lo <= hi without NaN"):
        GreedyStep(Polynomial(1, 1, degree=2), np.zeros((1, 1)), lo, hi)
    with pytest.raises(ValueError, match="control_bounds: need lo <= hi without NaN"):
        box_qp_argmin(np.eye(2)[None], np.zeros((1, 2)), np.zeros(1), [lo, lo], [hi, hi])


def _lspi(basis=None, M=60):
    rng = np.random.default_rng(1)
    x, u = rng.uniform(-1, 1, (M, 2)), rng.uniform(-1, 1, (M, 1))
    x_next = x + 0.1 * np.c_[x[:, 1], u[:, 0]]
    basis = basis or Polynomial(2, 1, degree=2)
    return LSPIf(basis, x, u, x_next, x[:3], 4, (-1, 1)), np.sum(x ** 2, 1), \
        np.sum(x_next ** 2, 1)


def test_a_policy_of_another_basis_is_refused():
    box = ([-1, -1], [1, 1])
    a, j, h = _lspi(QuadraticInControls(GaussianGrid(box, points=3, width=1.0), 1))
    b, _, _ = _lspi(QuadraticInControls(GaussianGrid(box, points=3, width=0.5), 1))
    policy = a.optimise(j, h)
    with pytest.raises(ValueError, match="policy: made with another basis"):
        b.evaluate(policy, j[:, None], h[:, None])
    again, _, _ = _lspi(QuadraticInControls(GaussianGrid(box, points=3, width=1.0), 1))
    np.testing.assert_allclose(again.evaluate(policy, j[:, None], h[:, None])[0],
                               a.evaluate(policy, j[:, None], h[:, None])[0])  # built alike


def test_non_finite_costs_and_steps_outside_the_horizon():
    lspi, j, h = _lspi()
    bad = j.copy()
    bad[0] = np.nan
    with pytest.raises(ValueError, match="running_cost: contains 1 non-finite"):
        lspi.optimise(bad, h)
    policy = lspi.optimise(j, h)
    with pytest.raises(ValueError, match="running_cost: contains 1 non-finite"):
        lspi.evaluate(policy, bad[:, None], h[:, None])
    for t in (-1, 4, 1.5):
        with pytest.raises(ValueError, match=r"t: must be an integer step in 0..3"):
            lspi.act(policy, t, lspi.x[:2])


def test_empty_data_and_a_bad_horizon_are_named():
    x = np.zeros((0, 2))
    with pytest.raises(ValueError, match="x: no rows"):
        LSPIf(Polynomial(2, 1, degree=2), x, np.zeros((0, 1)), x, np.zeros((1, 2)), 3, (-1, 1))
    with pytest.raises(ValueError, match="start_states: no rows"):
        LSPIf(Polynomial(2, 1, degree=2), np.ones((5, 2)), np.ones((5, 1)), np.ones((5, 2)),
              np.zeros((0, 2)), 3, (-1, 1))
    empty = Transitions(np.zeros((0, 2)), np.zeros((0, 1)), np.zeros((0, 2)), 0.02)
    with pytest.raises(ValueError, match=r"transitions: no samples \(M = 0\)"):
        ModelFreeOracle(empty, quadratic_basis(), Polynomial(2, 1, degree=2), np.zeros((1, 2)),
                        3, (-1, 1))
    data = Transitions(np.ones((5, 2)), np.ones((5, 1)), np.ones((5, 2)), 0.02)
    with pytest.raises(ValueError, match="horizon: must be a positive integer, got 'abc'"):
        ModelFreeOracle(data, quadratic_basis(), Polynomial(2, 1, degree=2), np.zeros((1, 2)),
                        "abc", (-1, 1))


@pytest.mark.parametrize("make, message", [
    (lambda: Polynomial(1.5, 1, degree=2), "nx, nu: need integers"),
    (lambda: Polynomial(2, 1, degree=2, max_u_degree=-1), "max_u_degree: must be a non-negative"),
    (lambda: Polynomial(2, 1, degree=2, scale=([-1, -1], [1, 1])), "scale: expected lo and hi of "
                                                                     "length 3"),
    (lambda: GaussianGrid(([-1, -1], [1, 1]), points=[3, 3, 3]), "points: expected one count or 2"),
    (lambda: Stacked(Polynomial(2, 1, degree=2), "x"), "every part must be a ValueBasis"),
])
def test_bases_refuse_bad_arguments_by_name(make, message):
    with pytest.raises(ValueError, match=message):
        make()
