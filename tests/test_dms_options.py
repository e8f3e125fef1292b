"""DMS's IPOPT options: what CasADi would convert silently (booleans, fractions for
integer options, non-finite values) is refused by name, as is an option IPOPT refuses only
when the solve starts; integral floats, numpy integers and numeric 0-d arrays pass."""

import numpy as np
import pytest

from models import point_mass
from ocp import OCP, quadratic_basis, solve_dms, solve_ilqg
from ocp.dms import _INTEGER_IPOPT


def _problem():
    return OCP(point_mass(0.05), quadratic_basis(), [0.8, 0.2], [1.0, 0.0], 0.02, 3)


@pytest.mark.parametrize("option", _INTEGER_IPOPT)
def test_every_integer_ipopt_option_refuses_a_fraction(option):
    problem = _problem()
    with pytest.raises(ValueError, match=f"ipopt_options: {option} must be an integer"):
        solve_dms(problem, **{option: 2.5})


def test_numeric_0d_arrays_are_numbers_for_ipopt_and_ilqg_and_nan_in_one_is_refused():
    problem = _problem()
    for solve, option, value in ((solve_dms, "max_iter", 50), (solve_ilqg, "box_iterations", 4)):
        result = solve(problem, **{option: np.array(value)})
        plain = solve(problem, **{option: value})
        assert result.success and np.array_equal(result.u, plain.u) and result.cost == plain.cost
    capped = solve_dms(problem, max_iter=np.array(0))  # the value is read, not just accepted
    assert not capped.success and capped.iterations == 0
    with pytest.raises(ValueError, match="ipopt_options: mu_init must be finite"):
        solve_dms(problem, mu_init=np.array(np.nan))
    with pytest.raises(ValueError, match="ipopt_options: max_iter=True; IPOPT has no boolean"):
        solve_dms(problem, max_iter=np.array(True))


@pytest.mark.parametrize("option, value, problem_text", [
    ("max_iter", 2.5, "max_iter must be an integer, got 2.5"),
    ("max_iter", np.True_, "max_iter=np.True_; IPOPT has no boolean options"),
    ("max_iter", True, "max_iter=True; IPOPT has no boolean options"),
    ("print_level", "0", "print_level must be an integer"),
    ("acceptable_tol", False, "acceptable_tol=False; IPOPT has no boolean options"),
])
def test_ipopt_options_casadi_would_convert_silently_are_refused(option, value, problem_text):
    # CasADi truncates max_iter=2.5 to 2 and reads True as 1; both used to solve "successfully"
    problem = _problem()
    with pytest.raises(ValueError, match=f"ipopt_options: {problem_text}"):
        solve_dms(problem, **{option: value})


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -np.inf])
def test_a_non_finite_ipopt_option_is_refused(value):
    # tol=nan used to "solve to acceptable level", tol=inf to stop at the first iterate
    problem = _problem()
    with pytest.raises(ValueError, match="ipopt_options: tol must be finite"):
        solve_dms(problem, tol=value)


def test_an_option_ipopt_refuses_only_when_solving_is_an_error_not_a_failed_result():
    # this IPOPT build has no HSL solvers; the option passes nlpsol and fails at the solve
    problem = _problem()
    with pytest.raises(ValueError, match="ipopt_options: IPOPT refused an option when solving"):
        solve_dms(problem, linear_solver="ma57")


def test_dms_names_a_problem_that_is_no_ocp():
    with pytest.raises(TypeError, match="problem: expected an OCP, got str"):
        solve_dms("problem")


def test_integral_floats_and_numpy_integers_are_accepted_for_integer_ipopt_options():
    problem = _problem()
    for value in (50.0, np.int64(50)):
        result = solve_dms(problem, max_iter=value)
        assert result.success and result.iterations <= 50
    capped = solve_dms(problem, max_iter=np.int32(0))
    assert not capped.success and capped.iterations == 0
