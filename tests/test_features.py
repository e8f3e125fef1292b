"""Tests of ocp/features.py: the epsilon-absolute value (footnote 2) and CostBasis (eq. 3).

Derivatives of eps_abs come from CasADi on the symbolic expression, not finite differences.
"""

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from models import maccepa, wrist
from ocp import OCP, CostBasis, eps_abs, hitting_basis, quadratic_basis

EPS = st.floats(min_value=1e-4, max_value=10.0, allow_nan=False)


def eps_abs_derivatives(eps: float) -> ca.Function:
    x = ca.SX.sym("x")
    e = eps_abs(x, eps)
    hess, _ = ca.hessian(e, x)
    return ca.Function("d", [x], [e, ca.jacobian(e, x), hess])


def reference_eps_abs(x, eps):
    x = np.asarray(x, dtype=float)
    a, b, c = -1 / (8 * eps**3), 3 / (4 * eps), -3 * eps / 8
    return np.where(np.abs(x) < eps, a * x**4 + b * x**2, np.abs(x) + c)


# ---------------------------------------------------------------- eps_abs

@settings(max_examples=40, deadline=None)
@given(eps=EPS, side=st.sampled_from([-1.0, 1.0]))
def test_eps_abs_is_c2_at_the_switch(eps, side):
    fn = eps_abs_derivatives(eps)
    delta = 1e-7
    for x in (side * eps * (1 - delta), side * eps, side * eps * (1 + delta)):
        value, slope, curvature = (float(v) for v in fn(x))
        assert value == pytest.approx(5 * eps / 8, rel=1e-6)
        assert slope == pytest.approx(side, abs=1e-6)
        assert curvature * eps == pytest.approx(0.0, abs=1e-5)


def test_eps_abs_branches_have_the_expected_derivatives():
    fn = eps_abs_derivatives(0.01)
    value, slope, curvature = (float(v) for v in fn(0.0))
    assert (value, slope) == (0.0, 0.0)
    assert curvature == pytest.approx(2 * 3 / (4 * 0.01))   # 2b at the origin
    value, slope, curvature = (float(v) for v in fn(-0.5))
    assert value == pytest.approx(0.5 - 3 * 0.01 / 8)
    assert (slope, curvature) == (-1.0, 0.0)


@settings(max_examples=60, deadline=None)
@given(x=st.floats(min_value=-1e3, max_value=1e3, allow_nan=False), eps=EPS)
def test_eps_abs_is_even_bounded_and_matches_the_formula(x, eps):
    v = eps_abs(x, eps)
    assert isinstance(v, float)
    assert v == eps_abs(-x, eps)
    assert v >= 0.0
    assert abs(v - abs(x)) <= 3 * eps / 8 * (1 + 1e-12) + 1e-12 * abs(x)
    assert v == pytest.approx(float(reference_eps_abs(x, eps)), rel=1e-12, abs=1e-300)


@settings(max_examples=30, deadline=None)
@given(xs=st.lists(st.floats(min_value=-5, max_value=5, allow_nan=False), min_size=1,
                   max_size=12), eps=st.sampled_from([1e-3, 0.01, 0.1, 1.0]))
def test_eps_abs_numpy_and_casadi_agree(xs, eps):
    s = ca.SX.sym("s")
    symbolic = ca.Function("f", [s], [eps_abs(s, eps)])
    numeric = eps_abs(np.array(xs), eps)
    expected = np.array([float(symbolic(x)) for x in xs])
    np.testing.assert_array_equal(numeric, expected)
    np.testing.assert_allclose(numeric, reference_eps_abs(xs, eps), rtol=1e-12, atol=1e-300)


def test_eps_abs_shapes_and_types():
    assert isinstance(eps_abs(0.5, 0.1), float)
    assert isinstance(eps_abs(np.float64(0.5), 0.1), float)
    grid = np.linspace(-1, 1, 6).reshape(2, 3)
    out = eps_abs(grid, 0.3)
    assert out.shape == (2, 3)
    np.testing.assert_allclose(out, reference_eps_abs(grid, 0.3), rtol=1e-14)
    assert eps_abs([0.0, 2.0], 1.0).tolist() == [0.0, 2.0 - 3 / 8]
    dm = eps_abs(ca.DM([0.05, -2.0]), 0.1)
    assert isinstance(dm, ca.DM)
    np.testing.assert_allclose(np.asarray(dm).ravel(), reference_eps_abs([0.05, -2.0], 0.1))
    assert isinstance(eps_abs(ca.MX.sym("m"), 0.1), ca.MX)
    assert eps_abs(np.zeros((0, 3)), 0.1).shape == (0, 3)


@pytest.mark.parametrize("eps", [0.0, -0.1, np.nan, np.inf])
def test_eps_abs_bad_eps(eps):
    with pytest.raises(ValueError, match="eps: must be positive and finite"):
        eps_abs(1.0, eps)


# ---------------------------------------------------------------- CostBasis

def test_feature_order_is_terminal_first():
    basis = CostBasis(running={"r_b": lambda x, u, xd: u[0], "r_a": lambda x, u, xd: x[0]},
                      terminal={"t_z": lambda x: x[1], "t_y": lambda x: x[0]})
    assert basis.names == ("t_z", "t_y", "r_b", "r_a")
    assert (basis.size, basis.n_terminal, basis.n_running) == (4, 2, 2)
    x = np.array([[1.0, 2.0], [3.0, 5.0]])
    u = np.array([[7.0]])
    np.testing.assert_allclose(basis.evaluate(x, u, 0.5), [5.0, 3.0, 7.0 * 0.5, 1.0 * 0.5])


def test_quadratic_basis_on_a_hand_computed_trajectory():
    basis = quadratic_basis()
    assert basis.names == ("state", "control")
    x = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    u = np.array([[1.0], [2.0]])
    # x_N . x_N = 25 + 36; sum u^2 dt = (1 + 4) 0.1
    np.testing.assert_allclose(basis.evaluate(x, u, 0.1), [61.0, 0.5], rtol=1e-15)


def hand_hitting_trajectory():
    target = np.deg2rad(30.0)
    x = np.array([[0.0, 0.0], [0.05, 4.0], [target + 0.1, 4.02]])
    u = np.array([[0.5, 0.2], [0.9, 0.1]])
    return x, u


def test_hitting_basis_numbers_by_hand():
    basis = hitting_basis()
    assert basis.names == ("accuracy", "velocity", "effort")
    x, u = hand_hitting_trajectory()
    dt = 0.02
    # accuracy: |0.1|_0.01 = 0.1 - 3(0.01)/8; velocity: -4.02
    # effort step 1: qddot = 4 / 0.02 = 200, Z qddot = 1.0 -> 1 - 0.00375
    # effort step 2: qddot = 0.02 / 0.02 = 1, Z qddot = 0.005 < eps ->
    #   -0.005^4 / (8e-6) + 0.75 * 0.005^2 / 0.01 = -7.8125e-5 + 1.875e-3 = 1.796875e-3
    expected = [0.09625, -4.02, (0.99625 + 1.796875e-3) * dt]
    np.testing.assert_allclose(basis.evaluate(x, u, dt), expected, rtol=1e-12)
    rates = basis.running_values(x[:-1], u, x[1:], dt)
    np.testing.assert_allclose(rates, [[0.99625], [1.796875e-3]], rtol=1e-12)
    np.testing.assert_allclose(basis.terminal_values(x), [[np.deg2rad(30) - 3 * 0.01 / 8, 0.0],
                                                          [np.deg2rad(30) - 0.05 - 0.00375, -4.0],
                                                          [0.09625, -4.02]], rtol=1e-12)


def test_hitting_basis_parameters_and_errors():
    basis = hitting_basis(target=0.0, Z=1.0, eps=0.5)
    x = np.array([[0.0, 0.0], [0.2, 1.0]])
    # accuracy 0.2 < eps: -0.2^4/(8 0.125) + 0.75 0.2^2/0.5; effort |1 * 1.0/1.0|_0.5 = 1 - 0.1875
    np.testing.assert_allclose(basis.evaluate(x, np.zeros((1, 2)), 1.0),
                               [-0.0016 + 0.06, -1.0, 0.8125], rtol=1e-12)
    for name in ("target", "Z", "eps"):
        with pytest.raises(ValueError, match=f"{name}: must be finite"):
            hitting_basis(**{name: np.nan})


def test_evaluate_batches_trajectories():
    basis = hitting_basis()
    x, u = hand_hitting_trajectory()
    x2 = x * np.array([1.1, -0.7])
    xs, us = np.stack([x, x2]), np.stack([u, u[::-1]])
    batch = basis.evaluate(xs, us, 0.02)
    assert batch.shape == (2, 3)
    np.testing.assert_allclose(batch[0], basis.evaluate(x, u, 0.02), rtol=1e-15)
    np.testing.assert_allclose(batch[1], basis.evaluate(x2, u[::-1], 0.02), rtol=1e-15)


def test_running_features_may_use_any_control():
    # terminal values are evaluated without building running features for a wrong nu
    basis = CostBasis(terminal={"q": lambda x: x[0]},
                      running={"extensor": lambda x, u, xd: u[1] ** 2})
    x = wrist().simulate([0.0, 0.0], np.tile([0.2, 0.6], (3, 1)), 0.02)
    xi = basis.evaluate(x, np.tile([0.2, 0.6], (3, 1)), 0.02)
    np.testing.assert_allclose(xi, [x[-1, 0], 3 * 0.36 * 0.02], rtol=1e-14)


@pytest.mark.parametrize("plant, x, u", [
    (wrist(), [0.2, -3.0], [0.7, 0.1]),
    (maccepa(), [0.1, 2.0, 0.5, 0.0, 1.0, -0.5], [0.8, 2.0]),
])
def test_running_features_agree_on_model_step_and_transition(plant, x, u):
    basis, dt = hitting_basis(), 0.02
    step = plant.discretize(dt)
    from_model = float(basis.step_function(step, dt)(x, u))
    x_next = np.asarray(step(x, u)).ravel()
    from_data = basis.running_values(np.array([x]), np.array([u]), x_next[None], dt)
    assert from_data.shape == (1, 1)
    assert from_model == pytest.approx(float(from_data[0, 0]), rel=1e-13)
    qddot = (x_next[1] - x[1]) / dt
    assert from_model == pytest.approx(float(eps_abs(0.005 * qddot, 0.01)), rel=1e-13)


def test_ocp_cost_is_weighted_features():
    plant, basis = wrist(), hitting_basis()
    w = np.array([0.6, 0.02, 0.38])
    problem = OCP(plant, basis, w, [0.0, 0.0], 0.02, 5)
    u = np.tile([0.9, 0.1], (5, 1))
    x, cost, xi = problem.evaluate(u)
    np.testing.assert_allclose(x, plant.simulate([0, 0], u, 0.02), rtol=1e-15)
    np.testing.assert_allclose(xi, basis.evaluate(x, u, 0.02), rtol=1e-15)
    assert cost == pytest.approx(float(w @ xi), rel=1e-15)


@pytest.mark.parametrize("x_shape, u_shape", [((4, 2), (4, 2)), ((2, 4, 2), (3, 3, 2)),
                                              ((4,), (3,)), ((2, 4, 2), (2, 3))])
def test_evaluate_shape_errors(x_shape, u_shape):
    with pytest.raises(ValueError, match=r"trajectories: expected x \(K, N\+1, nx\)"):
        hitting_basis().evaluate(np.zeros(x_shape), np.zeros(u_shape), 0.02)


@pytest.mark.parametrize("dt", [0.0, -0.02, np.nan, np.inf])
def test_bad_dt_is_rejected_by_name(dt):
    basis = hitting_basis()
    with pytest.raises(ValueError, match="dt: must be a positive finite number"):
        basis.evaluate(np.zeros((3, 2)), np.zeros((2, 2)), dt)
    with pytest.raises(ValueError, match="^dt: must be a positive finite number"):
        basis.running_values(np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((3, 2)), dt)


def test_running_values_shape_errors_name_the_transitions():
    with pytest.raises(ValueError, match="transitions: expected x"):
        hitting_basis().running_values(np.zeros((3, 2)), np.zeros((2, 2)), np.zeros((3, 2)), 0.02)


def test_weight_errors_name_the_basis():
    basis = hitting_basis()
    with pytest.raises(ValueError, match=r"weights: basis 'hitting' has 3 features "
                                         r"\['accuracy', 'velocity', 'effort'\], got 2 weights"):
        basis.check_weights([0.5, 0.5])
    with pytest.raises(ValueError, match="weights: basis 'quadratic' has 2 features"):
        OCP(wrist(), quadratic_basis(), [1.0, 1.0, 1.0], [0.0, 0.0], 0.02, 3)
    with pytest.raises(ValueError, match="weights: contains NaN or inf"):
        basis.check_weights([0.5, np.nan, 0.5])
    np.testing.assert_array_equal(basis.check_weights([[0.6, 0.02, 0.38]]), [0.6, 0.02, 0.38])


@pytest.mark.parametrize("kwargs, message", [
    ({}, "needs at least one terminal or running feature"),
    ({"terminal": {"a": lambda x: x[0]}, "running": {"a": lambda x, u, xd: u[0]}},
     "feature names must be unique"),
    ({"terminal": {"a": lambda x: x[0]}, "scales": {"b": 1.0}}, r"scales: unknown feature\(s\) b"),
    ({"terminal": {"a": lambda x: x[0]}, "scales": {"a": 0.0}}, "scales: every scale must be"),
])
def test_basis_construction_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        CostBasis(**kwargs)


def test_non_scalar_feature_is_named():
    basis = CostBasis(terminal={"whole_state": lambda x: x})
    with pytest.raises(ValueError, match=r"feature 'whole_state': must be scalar, got shape"):
        basis.evaluate(np.zeros((3, 2)), np.zeros((2, 1)), 0.1)


def test_scales_follow_feature_order():
    np.testing.assert_array_equal(hitting_basis().scales, [0.5, 30.0, 1.0])
    np.testing.assert_array_equal(quadratic_basis().scales, [1.0, 1.0])
