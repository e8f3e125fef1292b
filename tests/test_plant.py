"""Tests of models/: Plant validation, discretisation, simulation, and the three plants.

Equations checked: the wrist (14)-(16) of the paper and the MACCEPA model of notes.md,
each against hand-written numpy at a given point.
"""

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm

from models import Plant, check_finite, maccepa, point_mass, wrist

A_LIN = np.array([[0.0, 1.0], [-4.0, -0.5]])  # a damped oscillator
B_LIN = np.array([0.0, 2.0])


def linear_plant(bounds=(-np.inf, np.inf)) -> Plant:
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    return Plant("linear", x, u, ca.mtimes(ca.DM(A_LIN), x) + ca.DM(B_LIN) * u, bounds)


def plant_args(**changes):
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 2)
    args = {"name": "toy", "state": x, "control": u, "rhs": ca.vertcat(x[1], u[0] - u[1]),
                "control_bounds": ([0.0, 0.0], [1.0, 1.0])}
    args.update(changes)
    return args, x, u


# ---------------------------------------------------------------- construction errors

def test_valid_plant_has_sizes_names_and_bounds():
    args, _, _ = plant_args()
    p = Plant(**args)
    assert (p.nx, p.nu) == (2, 2)
    assert p.state_names == ("x_0", "x_1")
    lo, hi = p.control_bounds
    np.testing.assert_array_equal(lo, [0.0, 0.0])
    np.testing.assert_array_equal(hi, [1.0, 1.0])
    np.testing.assert_allclose(np.asarray(p.dynamics([0.0, 3.0], [0.7, 0.2])).ravel(), [3.0, 0.5])


def test_rhs_shape_mismatch_names_rhs():
    args, x, _ = plant_args()
    args["rhs"] = x[0]
    with pytest.raises(ValueError, match=r"rhs: expected shape \(2, 1\).*got \(1, 1\)"):
        Plant(**args)


@pytest.mark.parametrize("bad_state", [
    lambda x: 2 * x,                       # an expression, not symbols
    lambda x: ca.MX.sym("x", 2),           # not SX
    lambda x: x.T,                         # a row
])
def test_non_symbolic_state_is_rejected(bad_state):
    args, x, _ = plant_args()
    args["state"] = bad_state(x)
    with pytest.raises(ValueError, match="state: must be a column casadi.SX of pure symbols"):
        Plant(**args)


def test_non_symbolic_control_is_rejected():
    args, _, u = plant_args()
    args["control"] = u + 1
    with pytest.raises(ValueError, match="control: must be a column"):
        Plant(**args)


def test_free_symbols_are_named():
    args, x, u = plant_args()
    stiffness = ca.SX.sym("stiffness")
    args["rhs"] = ca.vertcat(x[1], -stiffness * x[0] + u[0])
    with pytest.raises(ValueError, match="rhs: free symbols not in state or control: stiffness"):
        Plant(**args)


def test_lo_greater_than_hi_names_the_control():
    args, _, _ = plant_args(control_bounds=([0.0, 2.0], [1.0, 1.0]))
    with pytest.raises(ValueError, match=r"lo > hi for control 'u_1' \(2.0 > 1.0\)"):
        Plant(**args)


@pytest.mark.parametrize("bounds", [([0.0, np.nan], [1.0, 1.0]), ([0.0, 0.0], [np.nan, 1.0])])
def test_nan_bounds_are_rejected(bounds):
    args, _, _ = plant_args(control_bounds=bounds)
    with pytest.raises(ValueError, match="control_bounds: NaN in bounds"):
        Plant(**args)


@pytest.mark.parametrize("bounds, side", [(([0.0, 0.0, 0.0], [1.0, 1.0]), "lo"),
                                          (([0.0, 0.0], [1.0, 1.0, 1.0]), "hi"),
                                          ((0.0, [[1.0, 1.0]]), "hi")])
def test_wrong_bounds_length_is_rejected(bounds, side):
    args, _, _ = plant_args(control_bounds=bounds)
    with pytest.raises(ValueError, match=f"control_bounds: {side} must be a scalar or have "
                                         f"length nu=2"):
        Plant(**args)


def test_bounds_must_be_a_pair():
    args, _, _ = plant_args(control_bounds=(0.0, 1.0, 2.0))
    with pytest.raises(ValueError, match=r"control_bounds: expected a pair \(lo, hi\)"):
        Plant(**args)


def test_scalar_and_infinite_bounds_broadcast():
    args, _, _ = plant_args(control_bounds=(-np.inf, 3.0))
    p = Plant(**args)
    assert p.control_lower.tolist() == [-np.inf, -np.inf]
    assert p.control_upper.tolist() == [3.0, 3.0]


def test_wrong_number_of_names_is_rejected():
    args, _, _ = plant_args(state_names=("q",))
    with pytest.raises(ValueError, match="state_names: expected 2 names, got 1"):
        Plant(**args)


# ---------------------------------------------------------------- discretize

def test_rk4_step_is_the_fourth_order_taylor_polynomial_on_a_linear_system():
    plant, dt = linear_plant(), 0.1
    step = plant.discretize(dt)
    M = A_LIN * dt
    phi = np.eye(2) + M + M @ M / 2 + M @ M @ M / 6 + M @ M @ M @ M / 24
    x0 = np.array([0.3, -1.2])
    np.testing.assert_allclose(np.asarray(step(x0, 0.0)).ravel(), phi @ x0, rtol=1e-14)


def test_rk4_global_error_is_fourth_order_against_expm():
    plant, T = linear_plant(), 1.0
    x0 = np.array([1.0, 0.0])
    exact = expm(A_LIN * T) @ x0
    errors = []
    for n in (10, 20, 40):
        x = plant.simulate(x0, np.zeros((n, 1)), T / n)
        errors.append(np.linalg.norm(x[-1] - exact))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    np.testing.assert_allclose(orders, 4.0, atol=0.15)
    assert errors[-1] < 1e-6


def test_rk4_substeps_equal_smaller_steps():
    plant = linear_plant()
    x0, u = np.array([0.4, 0.1]), 0.7
    two_sub = np.asarray(plant.discretize(0.2, substeps=2)(x0, u)).ravel()
    half = plant.discretize(0.1)
    two_steps = np.asarray(half(half(x0, u), u)).ravel()
    np.testing.assert_allclose(two_sub, two_steps, rtol=1e-14)
    # and the sub-stepped map is closer to the exact affine flow
    exact = expm(A_LIN * 0.2) @ x0 + np.linalg.solve(A_LIN, (expm(A_LIN * 0.2) - np.eye(2))) \
        @ B_LIN * u
    one = np.asarray(plant.discretize(0.2)(x0, u)).ravel()
    assert np.linalg.norm(two_sub - exact) < np.linalg.norm(one - exact) / 10


def test_euler_matches_x_plus_dt_f():
    plant = wrist()
    x0, u, dt = np.array([0.2, -1.5]), np.array([0.3, 0.6]), 0.02
    f = np.asarray(plant.dynamics(x0, u)).ravel()
    euler = np.asarray(plant.discretize(dt, "euler")(x0, u)).ravel()
    np.testing.assert_allclose(euler, x0 + dt * f, rtol=1e-14)
    x1 = x0 + dt / 2 * f
    x2 = x1 + dt / 2 * np.asarray(plant.dynamics(x1, u)).ravel()
    np.testing.assert_allclose(np.asarray(plant.discretize(dt, "euler", 2)(x0, u)).ravel(), x2,
                               rtol=1e-14)
    # RK4 and Euler differ at first order in dt
    rk4 = np.asarray(plant.discretize(dt)(x0, u)).ravel()
    assert np.linalg.norm(rk4 - euler) > 1e-4


def test_discretize_is_cached_and_sx():
    plant = linear_plant()
    a, b = plant.discretize(0.05), plant.discretize(0.05)
    assert a is b and a.is_a("SXFunction")
    assert plant.discretize(0.05, "euler") is not a


@pytest.mark.parametrize("kwargs, message", [
    ({"dt": 0.0}, "dt: must be a positive finite number"),
    ({"dt": np.nan}, "dt: must be a positive finite number"),
    ({"dt": 0.1, "method": "rk45"}, r"method \(an OCP's integrator\): expected 'rk4' or 'euler'"),
    ({"dt": 0.1, "substeps": 0}, "substeps: must be a positive integer"),
    ({"dt": 0.1, "substeps": 1.5}, "substeps: must be a positive integer"),
    ({"dt": 0.1, "substeps": float("nan")}, "substeps: must be a positive integer"),
    ({"dt": 0.1, "substeps": float("inf")}, "substeps: must be a positive integer"),
    ({"dt": 0.1, "substeps": None}, "substeps: must be a positive integer"),
])
def test_discretize_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        linear_plant().discretize(**kwargs)


# ---------------------------------------------------------------- simulate

def test_simulate_shape_and_steps():
    plant = wrist()
    controls = np.tile([0.8, 0.1], (7, 1))
    x = plant.simulate([0.0, 0.0], controls, 0.02)
    assert x.shape == (8, 2)
    step = plant.discretize(0.02)
    np.testing.assert_allclose(x[3], np.asarray(step(x[2], controls[2])).ravel(), rtol=1e-14)
    assert x[-1, 0] > 0  # flexor drives q positive
    np.testing.assert_array_equal(plant.simulate([0.1, 0.2], np.zeros((0, 2)), 0.02), [[0.1, 0.2]])


@pytest.mark.parametrize("x0, controls, message", [
    ([0.0, 0.0, 0.0], np.zeros((3, 2)), r"x0: expected shape \(2,\), got \(3,\)"),
    ([0.0, 0.0], np.zeros((3, 3)), r"controls: expected shape \(any, 2\), got \(3, 3\)"),
    ([np.nan, 0.0], np.zeros((3, 2)), "x0: contains 1 non-finite value"),
    ([0.0, 0.0], np.array([[0.0, np.inf], [np.nan, 0.0]]), "controls: contains 2 non-finite"),
])
def test_simulate_bad_input(x0, controls, message):
    with pytest.raises(ValueError, match=message):
        wrist().simulate(x0, controls, 0.02)


def test_check_finite_any_size_and_errors():
    assert check_finite("a", [[1, 2, 3]], (-1, 3)).shape == (1, 3)
    with pytest.raises(ValueError, match=r"a: expected shape \(any, 2\), got \(3,\)"):
        check_finite("a", [1, 2, 3], (-1, 2))


# ---------------------------------------------------------------- parameter validation

@pytest.mark.parametrize("factory, kwargs, message", [
    (point_mass, {"mass": 0.0}, "mass: must be positive and finite"),
    (point_mass, {"mass": np.nan}, "mass: must be positive and finite"),
    (point_mass, {"input_scale": np.inf}, "input_scale: must be finite"),
    (wrist, {"stiffness": 1.0}, r"wrist: unknown parameter\(s\) stiffness"),
    (wrist, {"k0": np.nan}, r"wrist: non-finite parameter\(s\) k0"),
    (wrist, {"damping_scale": np.inf}, r"wrist: non-finite parameter\(s\) damping_scale"),
    (maccepa, {"spring": 1.0, "kappa": 300.0}, r"maccepa: unknown parameter\(s\) spring"),
    (maccepa, {"kappa": np.inf, "B": np.nan}, r"maccepa: non-finite parameter\(s\) kappa, B"),
])
def test_plant_parameter_validation(factory, kwargs, message):
    with pytest.raises(ValueError, match=message):
        factory(**kwargs)


def test_point_mass_is_eq_12():
    p = point_mass(mass=0.05, input_scale=0.8)
    xdot = np.asarray(p.dynamics([1.0, 2.0], 0.3)).ravel()
    np.testing.assert_allclose(xdot, [2.0, 0.8 * 0.3 / 0.05], rtol=1e-15)


# ---------------------------------------------------------------- wrist

def qddot(plant, x, u):
    return float(np.asarray(plant.dynamics(x, u)).ravel()[1])


def test_wrist_sign_convention():
    p = wrist()
    assert qddot(p, [0.0, 0.0], [1.0, 0.0]) > 0   # flexor drives q positive
    assert qddot(p, [0.0, 0.0], [0.0, 1.0]) < 0   # extensor drives q negative
    assert qddot(p, [0.0, 0.0], [0.5, 0.5]) == pytest.approx(0.0, abs=1e-12)
    assert qddot(p, [0.3, 0.0], [0.0, 0.0]) < 0   # passive torque is restoring
    assert qddot(p, [-0.3, 0.0], [0.0, 0.0]) > 0
    assert qddot(p, [0.0, 2.0], [0.0, 0.0]) < 0   # and damps motion


def test_wrist_equations_at_a_hand_computed_point():
    a, k0, gk, b0, gb, gr, inertia, friction = 0.025, 810.8, 1621.6, 54.1, 108.1, -0.05, \
        4.51e-3, 0.005
    q, qd, u = 0.2, -1.5, np.array([0.3, 0.6])
    arms = np.array([a, -a])
    tension = (k0 + gk * u) * (gr * u - (-arms * q)) - (b0 + gb * u) * (-arms * qd)
    expected = (-arms @ tension - friction * qd) / inertia
    assert qddot(wrist(), [q, qd], u) == pytest.approx(expected, rel=1e-13)
    # with u = 0: tau = -2 k0 a^2 q - (2 b0 a^2 + friction) qdot
    passive = (-2 * k0 * a**2 * q - (2 * b0 * a**2 + friction) * qd) / inertia
    assert qddot(wrist(), [q, qd], [0.0, 0.0]) == pytest.approx(passive, rel=1e-13)


def derivative_of_qddot(plant, wrt, x, u):
    xs, us = ca.SX.sym("x", 2), ca.SX.sym("u", 2)
    jac = ca.jacobian(plant.dynamics(xs, us)[1], xs)
    return float(ca.Function("j", [xs, us], [jac])(x, u)[wrt])


@pytest.mark.parametrize("u", [[0.0, 0.0], [0.3, 0.7], [1.0, 1.0]])
def test_damping_scale_multiplies_muscle_damping(u):
    a, b0, gb, inertia, friction = 0.025, 54.1, 108.1, 4.51e-3, 0.005
    x = [0.1, 0.4]
    muscle = a**2 * np.sum(b0 + gb * np.asarray(u))  # damping torque per rad/s from B(u)
    for scale in (1.0, 1.5):
        slope = derivative_of_qddot(wrist(damping_scale=scale), 1, x, u)
        assert -slope * inertia == pytest.approx(friction + scale * muscle, rel=1e-12)
    stiff_1 = derivative_of_qddot(wrist(), 0, x, u)
    stiff_15 = derivative_of_qddot(wrist(damping_scale=1.5), 0, x, u)
    assert stiff_15 == pytest.approx(stiff_1, rel=1e-14)  # stiffness is unchanged


def test_wrist_parameter_override_reaches_the_dynamics():
    stiff = derivative_of_qddot(wrist(k0=2 * 810.8), 0, [0.0, 0.0], [0.0, 0.0])
    assert stiff == pytest.approx(-2 * 2 * 810.8 * 0.025**2 / 4.51e-3, rel=1e-13)


# ---------------------------------------------------------------- MACCEPA

def test_maccepa_equations_at_a_hand_computed_point():
    kappa, B, C, r_d, inertia, d, alpha = 323.0, 0.03, 0.18, 0.01, 6.13e-3, 2.4e-3, 25.0
    x = np.array([0.1, 0.5, 0.4, -0.2, 1.0, 0.3])
    u = np.array([0.2, 1.5])
    q, qd, m1, m1d, m2, m2d = x
    angle = m1 - q
    gamma = np.sqrt(B**2 + C**2 - 2 * B * C * np.cos(angle))
    beta = r_d * m2 - (C - B)
    tau = kappa * B * C * np.sin(angle) * (1 + beta / gamma)
    expected = [qd, (tau - d * qd) / inertia,
                m1d, alpha**2 * (u[0] - m1) - 2 * alpha * m1d,
                m2d, alpha**2 * (u[1] - m2) - 2 * alpha * m2d]
    p = maccepa()
    assert (p.nx, p.nu) == (6, 2)
    np.testing.assert_allclose(np.asarray(p.dynamics(x, u)).ravel(), expected, rtol=1e-13)
    # The same point by hand: a = 0.3, gamma = sqrt(0.0333 - 0.0108 cos 0.3) = 0.151599,
    # beta = -0.14, tau = 323 * 0.0054 * sin(0.3) * (1 - 0.14 / 0.151599) = 0.0394385 N m,
    # qddot = (0.0394385 - 2.4e-3 * 0.5) / 6.13e-3 = 6.23793 rad/s^2.
    assert tau == pytest.approx(0.0394385, rel=1e-5)
    assert qddot(p, x, u) == pytest.approx(6.23793, rel=1e-5)


def test_maccepa_bounds_and_equilibrium():
    p = maccepa()
    np.testing.assert_allclose(p.control_lower, [-np.pi / 2, 0.0])
    np.testing.assert_allclose(p.control_upper, [np.pi / 2, np.pi])
    # q = m1: no spring torque; servos at rest at their command
    x = [0.3, 0.0, 0.3, 0.0, 1.0, 0.0]
    np.testing.assert_allclose(np.asarray(p.dynamics(x, [0.3, 1.0])).ravel(), np.zeros(6),
                               atol=1e-12)
    assert qddot(p, [0.0, 0.0, 0.5, 0.0, 1.0, 0.0], [0.5, 1.0]) > 0  # m1 > q pulls q up
