"""A user's own plants and problems: what is refused up front, by name, and what works."""

from __future__ import annotations

import json
import re
import warnings

import casadi as ca
import numpy as np
import pytest

from models import Plant, maccepa, point_mass, wrist
from models.plant import function_name
from ocp import OCP, CostBasis, hitting_basis, quadratic_basis, solve_dms, solve_ilqg

W = [0.6, 0.02, 0.38]


def pendulum(name="pendulum", bounds=(-2.0, 2.0)):
    q, qdot, tau = ca.SX.sym("q"), ca.SX.sym("qdot"), ca.SX.sym("tau")
    rhs = ca.vertcat(qdot, (tau - 0.02 * qdot - 1.47 * ca.sin(q)) / 0.045)
    return Plant(name, ca.vertcat(q, qdot), tau, rhs, control_bounds=bounds)


def problem(plant=None, **changes):
    args = dict(plant=plant or pendulum(), basis=hitting_basis(np.deg2rad(60), 0.005, 0.01),
                weights=W, x0=[0.0, 0.0], dt=0.02, horizon=25)
    return OCP(**{**args, **changes})


@pytest.mark.parametrize("name", ["my pend", "pend-1", "pend_", "my__pend", "1pend", ""])
def test_any_plant_name_solves(name):
    plant = pendulum(name)
    assert plant.name == name and plant.ident == function_name(name)
    a, b = solve_ilqg(problem(plant)), solve_dms(problem(plant))
    assert a.success and b.success
    assert abs(a.cost - b.cost) <= 1e-6 * abs(b.cost)


def test_basis_that_does_not_fit_the_plant_is_refused_at_construction():
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    one = Plant("one", x, u, -x + u, (-1, 1))
    with pytest.raises(ValueError, match=r"feature 'velocity': cannot be built for nx=1, nu=1"):
        problem(one, x0=[0.0])
    uses_u1 = CostBasis(terminal={"end": lambda x: x[0] ** 2},
                        running={"second": lambda x, u, xd: u[1] ** 2}, name="two controls")
    with pytest.raises(ValueError, match=r"basis 'two controls', feature 'second'"):
        problem(basis=uses_u1, weights=[1.0, 1.0])


@pytest.mark.parametrize("terminal, running, problem_text", [
    ({"end": lambda x: None}, {}, "feature 'end': returned NoneType None, not one CasADi "
                                  "expression; a terminal feature is f(x)"),
    ({"end": lambda x, y: x[0]}, {}, "feature 'end': cannot be built (TypeError: <lambda>() "
                                     "missing 1 required positional argument: 'y')"),
    ({"end": lambda x: x[0]}, {"run": lambda x, u: u[0]},
     "feature 'run': cannot be built (TypeError: <lambda>() takes 2 positional arguments but 3 "
     "were given); a terminal feature is f(x), a running one f(x, u, xdot)"),
])
def test_a_feature_of_the_wrong_form_is_named_without_a_misleading_hint(terminal, running,
                                                                        problem_text):
    # these used to get "does it index a state or control the plant lacks?"
    basis = CostBasis(terminal=terminal, running=running, name="mine")
    with pytest.raises(ValueError, match=re.escape(problem_text)) as info:
        problem(basis=basis, weights=[1.0] * basis.size)
    assert "lacks" not in str(info.value)


def test_feature_with_a_free_symbol_is_refused():
    gain = ca.SX.sym("gain")
    basis = CostBasis(terminal={"end": lambda x: gain * x[0] ** 2})
    with pytest.raises(ValueError, match=r"feature 'end': depends on symbols that are not "
                                         r"its arguments: gain"):
        problem(basis=basis, weights=[1.0])


def test_problem_does_not_change_with_the_callers_arrays():
    w, x0 = np.array(W), np.array([0.1, 0.0])
    p = problem(weights=w, x0=x0)
    w[:], x0[:] = np.nan, np.nan
    assert np.allclose(p.weights, W) and np.allclose(p.x0, [0.1, 0.0])
    with pytest.raises(ValueError, match="read-only"):
        p.weights[0] = 1.0
    assert solve_ilqg(p).success


@pytest.mark.parametrize("changes, message", [
    ({"weights": {"a": 1}}, "weights: expected 3 numbers"),
    ({"weights": "abc"}, "weights: expected 3 numbers"),
    ({"basis": hitting_basis(eps=1.0), "weights": None}, "weights: expected 3 numbers"),
])
def test_bad_weights_are_named(changes, message):
    with pytest.raises(ValueError, match=message):
        problem(**changes)


@pytest.mark.parametrize("eps", [0.0, -1.0])
def test_hitting_basis_refuses_a_non_positive_eps(eps):
    with pytest.raises(ValueError, match="eps: must be positive"):
        hitting_basis(eps=eps)


def test_plant_refusals_name_the_field():
    q, qdot, u = ca.SX.sym("q"), ca.SX.sym("qdot"), ca.SX.sym("u")
    with pytest.raises(ValueError, match="control_bounds: expected a pair"):
        Plant("p", ca.vertcat(q, qdot), u, ca.vertcat(qdot, u), None)
    with pytest.raises(ValueError, match="every entry must be a distinct symbol"):
        Plant("p", ca.vertcat(q, q), u, ca.vertcat(qdot, u), (-1, 1))
    with pytest.raises(ValueError, match="every entry must be a distinct symbol"):
        Plant("p", ca.vertcat(q, qdot), q, ca.vertcat(qdot, q), (-1, 1))
    with pytest.raises(ValueError, match="rhs: expected a casadi.SX column"):
        Plant("p", ca.vertcat(q, qdot), u, "qdot, u", (-1, 1))
    for constant in (ca.DM.zeros(2), np.zeros(2), np.array([qdot, u], dtype=object)):
        assert Plant("p", ca.vertcat(q, qdot), u, constant, (-1, 1)).rhs.shape == (2, 1)
    listed = Plant("p", ca.vertcat(q, qdot), u, [qdot, u - qdot], (-1, 1))  # a list is vertcat
    assert np.allclose(listed.simulate([0, 0], [[1.0]], 0.1)[-1], [0.004837, 0.095163],
                       atol=1e-6)


@pytest.mark.parametrize("make, params, message", [
    (wrist, {"inertia": 0.0}, r"inertia = 0.0 \(must be > 0\)"),
    (wrist, {"friction": -1.0}, r"friction = -1.0 \(must be >= 0\)"),
    (maccepa, {"inertia": -1.0}, r"inertia = -1.0 \(must be > 0\)"),
    (maccepa, {"servo_bandwidth": 0.0}, r"servo_bandwidth = 0.0 \(must be > 0\)"),
])
def test_physically_invalid_model_parameters(make, params, message):
    with pytest.raises(ValueError, match=message):
        make(**params)


def test_ilqg_refuses_a_plant_without_controls_and_bad_option_types():
    q, qdot = ca.SX.sym("q"), ca.SX.sym("qdot")
    free = Plant("free", ca.vertcat(q, qdot), ca.SX.sym("u", 0), ca.vertcat(qdot, -q), ([], []))
    basis = CostBasis(terminal={"end": lambda x: x[0] ** 2})
    p = OCP(free, basis, [1.0], [1.0, 0.0], 0.02, 10)
    with pytest.raises(ValueError, match=r"plant: 'free' has no controls \(nu = 0\)"):
        solve_ilqg(p)
    with pytest.raises(ValueError, match="tol: must be a number, got None"):
        solve_ilqg(problem(), tol=None)


def test_a_failed_solve_returns_no_gains_and_warm_starts_open_loop():
    q, qdot, u = ca.SX.sym("q"), ca.SX.sym("qdot"), ca.SX.sym("u")
    kink = Plant("kink", ca.vertcat(q, qdot), u, ca.vertcat(qdot, u + ca.sqrt(ca.fabs(q))),
                 (-1, 1))
    p = problem(kink, horizon=10)
    failed = solve_ilqg(p)  # d sqrt|q| / dq is infinite at the start q = 0
    assert not failed.success and "non-finite" in failed.message
    assert failed.K is None and failed.k is None
    again = solve_ilqg(p.replace(x0=[0.1, 0.0]), initial_guess=failed, max_iterations=0)
    assert np.array_equal(again.u, np.clip(failed.u, -1, 1))  # its controls, not a bound
    good = solve_ilqg(problem())
    good.K[3, 0, 0] = np.nan
    with pytest.raises(ValueError, match="initial_guess: its K contains NaN or inf"):
        solve_ilqg(problem(), initial_guess=good)


def test_the_c_loops_log_equals_the_python_loops_list():
    native, python = solve_ilqg(problem()), solve_ilqg(problem(), native=False)
    assert type(native.log) is not list and type(python.log) is list
    assert native.log == python.log and python.log == native.log
    assert json.loads(json.dumps(list(native.log)))[0]["iteration"] == 1
    assert native.log != python.log[:-1]


@pytest.mark.parametrize("option", ["compile", "expand", "node_shift"])
def test_boolean_build_options_are_not_taken_as_truthy(option):
    with pytest.raises(ValueError, match=f"{option}: expected True or False, got 'yes'"):
        solve_ilqg(problem(), **{option: "yes"})


def test_control_units_label_the_plots_and_are_checked(tmp_path, monkeypatch):
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from models import point_mass
    from studies.report import plot_solution
    assert wrist().control_units == ("-", "-") and maccepa().control_units == ("rad", "rad")
    assert point_mass().control_units == ("N",)
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    assert Plant("p", x, u, -x + u, (-1, 1)).control_units == ("",)
    with pytest.raises(ValueError, match="control_units: expected one string per control"):
        Plant("p", x, u, -x + u, (-1, 1), control_units="N")
    with pytest.raises(ValueError, match="^control_units: expected 1 names, got 2"):
        Plant("p", x, u, -x + u, (-1, 1), control_units=("N", "m"))
    labels = []
    save = Figure.savefig
    monkeypatch.setattr(Figure, "savefig", lambda fig, *a, **k: (
        labels.append(fig.axes[1].get_ylabel()), save(fig, *a, **k))[1])
    problem = OCP(point_mass(), quadratic_basis(), [0.8, 0.2], [1.0, 0.0], 0.02, 5)
    assert plot_solution(problem, solve_ilqg(problem), tmp_path / "s.png").exists()
    assert labels == ["control [N]"]


def test_walkthrough_mistakes_are_refused_by_name():
    """What a new user's first tries hit (2026-12-18 walkthrough): each error names the
    argument and the problem, not a flattened shape or CasADi's type signature."""
    with pytest.raises(ValueError, match=r"^x0: expected shape \(2,\), got \(2, 2\)"):
        problem(x0=np.zeros((2, 2)))
    assert problem(x0=np.zeros((2, 1))).x0.shape == (2,)  # a column vector is a state
    with pytest.raises(ValueError, match=r"^x0: expected shape \(2,\), got \(3, 1\)"):
        problem(x0=np.zeros((3, 1)))
    with pytest.raises(ValueError, match="^ipopt_options: tol must be a number, got 'x'"):
        solve_dms(problem(), tol="x")
    with pytest.raises(ValueError, match="^ipopt_options: x_init = .* keywords are "
                                         "initial_guess and compile"):
        solve_dms(problem(), x_init=np.zeros((26, 2)))
    with pytest.raises(ValueError, match="^ipopt_options: type mismatch \\(an option's value "
                                         "is of the wrong kind"):
        solve_dms(problem(), mu_strategy=3)
    for value in (np.array("adaptive"), np.str_("adaptive")):  # numpy strings are strings
        assert solve_dms(problem(), mu_strategy=value).success
    with pytest.raises(ValueError, match="^ipopt_options: mu_strategy = b'adaptive' is not"):
        solve_dms(problem(), mu_strategy=b"adaptive")
    for Z in (-1.0, 0.0):
        with pytest.raises(ValueError, match="^Z: must be positive"):
            hitting_basis(Z=Z)
    q, u = ca.SX.sym("q"), ca.SX.sym("u")
    with pytest.raises(ValueError, match="^state_names: expected 1 names, got 2"):
        Plant("p", q, u, -q + u, (-1, 1), state_names=("a", "b"))


def test_no_gcc_on_the_path_is_said_once(monkeypatch):
    """Without gcc the automatic build runs the SX passes and says so, once per process."""
    import ocp.ilqg_build as build

    monkeypatch.setattr(build.shutil, "which", lambda name: None)
    monkeypatch.setattr(build, "_NO_GCC_WARNED", build.threading.Event())
    lqr = OCP(point_mass(0.05), quadratic_basis(), [0.8, 0.2], [1.0, -0.5], 0.02, 5)
    with pytest.warns(UserWarning, match="gcc is not on the PATH.*compile=False"):
        fns = build.build_ilqg(lqr)
    assert fns.backward.class_name() == "SXFunction"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a second structure, and compile=False, say nothing
        build.build_ilqg(lqr.replace(horizon=6))
        build.build_ilqg(lqr.replace(horizon=8), compile=False)
