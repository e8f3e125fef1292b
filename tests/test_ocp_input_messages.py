"""Wrong inputs to OCP, initial_controls and solve_ilqg: refused by field name, with the
problem stated (not numpy's, posixpath's or int()'s message), and an empty MFAL_CACHE."""

from __future__ import annotations

import os
import pathlib
import re
import shutil

import numpy as np
import pytest

from models.point_mass import point_mass
from ocp import OCP, initial_controls, quadratic_basis, solve_dms, solve_ilqg
from ocp.ilqg_gcc import default_cache_dir
from ocp.problem import check_problem

PLANT = point_mass(0.05)


def problem(plant=PLANT, **changes):
    args = dict(plant=plant, basis=quadratic_basis(), weights=[1.0, 0.1], x0=[1.0, 0.0],
                dt=0.02, horizon=10)
    return OCP(**{**args, **changes})


# 1. boolean options take only True/False (bool or numpy bool)

@pytest.mark.parametrize("name", ["fused", "native", "compile", "expand", "node_shift"])
@pytest.mark.parametrize("value", ["no", "False", 1, 0, None, [True]])
def test_boolean_options_refuse_anything_but_true_or_false(name, value):
    if value is None and name in ("compile", "expand"):
        pytest.skip("None is their documented default (automatic)")
    msg = re.escape(f"{name}: expected True or False, got {value!r}")
    with pytest.raises(ValueError, match=msg):
        solve_ilqg(problem(), **{name: value})


@pytest.mark.parametrize("name", ["fused", "native"])
def test_boolean_options_take_numpy_bools(name):
    p = problem()
    a, b = solve_ilqg(p, **{name: np.True_}), solve_ilqg(p, **{name: True})
    assert a.success and np.array_equal(a.u, b.u)
    assert solve_ilqg(p, **{name: np.False_}).success


def test_one_is_refused_even_after_true_was_cached():
    p = problem()
    assert solve_ilqg(p, fused=True).success  # 1 == True: same cache key before the fix
    with pytest.raises(ValueError, match="fused: expected True or False, got 1"):
        solve_ilqg(p, fused=1)
    assert solve_ilqg(p, tol=1e-10).success
    with pytest.raises(ValueError, match="tol: must be a number, got True"):
        solve_ilqg(p, tol=True)


@pytest.mark.parametrize("value", [1, 0, "yes", None])
def test_second_order_takes_a_bool_or_rhs(value):
    with pytest.raises(ValueError, match=re.escape(
            f"second_order: expected False, True or 'rhs', got {value!r}")):
        solve_ilqg(problem(), second_order=value)


# 2. x0 and initial guesses must be numbers

@pytest.mark.parametrize("value, got", [
    ("ab", "got str 'ab'"), (None, "got None"), ("12", "got str '12'"),
    (["1", "2"], "got list ['1', '2']"), ([1.0, "a"], "got list [1.0, 'a']"),
    ({"q": 1.0}, "got dict {'q': 1.0}"), ([[1.0], [2.0, 3.0]], "got list [[1.0], [2.0, 3.0]]"),
])
def test_x0_must_be_numbers_of_the_state_shape(value, got):
    with pytest.raises(ValueError, match=re.escape(f"x0: must be numbers of shape (2,), {got}")):
        problem(x0=value)


def test_x0_of_the_wrong_size_still_names_the_shape():
    with pytest.raises(ValueError, match=r"x0: expected shape \(2,\), got \(3,\)"):
        problem(x0=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="x0: contains 1 non-finite value"):
        problem(x0=[np.nan, 0.0])


@pytest.mark.parametrize("guess, got", [("x", "got str 'x'"), ("1", "got str '1'"),
                                        ({}, "got dict {}"), (["a"] * 10, "got list ['a',")])
def test_initial_guess_must_be_numbers(guess, got):
    p = problem()
    msg = re.escape("initial_guess: must be numbers of shape (10, 1) or (10,), " + got)
    with pytest.raises(ValueError, match=msg):
        solve_ilqg(p, initial_guess=guess)
    with pytest.raises(ValueError, match=msg):
        initial_controls(p, guess)


def test_initial_guess_shape_with_several_controls():
    from models import wrist
    plant = wrist()
    p = OCP(plant, quadratic_basis(), [1.0, 0.1], np.zeros(plant.nx), 0.02, 5)
    with pytest.raises(ValueError, match=re.escape(
            "initial_guess: must be numbers of shape (5, 2), got str 'x'")):
        initial_controls(p, "x")
    with pytest.raises(ValueError, match=r"initial_guess: expected shape \(5, 2\)"):
        initial_controls(p, np.zeros((2, 5)))


def test_good_guesses_still_work():
    p = problem()
    np.testing.assert_array_equal(initial_controls(p, np.zeros(10)), np.zeros((10, 1)))
    np.testing.assert_array_equal(initial_controls(p, [[0.5]] * 10), np.full((10, 1), 0.5))
    cold = solve_ilqg(p)
    warm = solve_ilqg(p, initial_guess=cold)  # started at the optimum: stays there
    assert warm.success and warm.iterations == 0
    np.testing.assert_allclose(warm.u, cold.u, rtol=0, atol=1e-12)  # measured 0
    # and that is the optimum: DMS's controls within 3.1e-14 (measured; the bound leaves room
    # for both solvers' stopping tolerances on other platforms)
    np.testing.assert_allclose(warm.u, solve_dms(p).u, rtol=0, atol=1e-7)


# 3. the problem itself

@pytest.mark.parametrize("value", ["prob", None, 3.0, {"plant": PLANT}])
def test_solve_ilqg_needs_an_ocp(value):
    with pytest.raises(TypeError, match=f"problem: expected an OCP, got {type(value).__name__}"):
        solve_ilqg(value)
    with pytest.raises(TypeError, match=f"problem: expected an OCP, got {type(value).__name__}"):
        check_problem(value)


def test_check_problem_passes_an_ocp():
    assert check_problem(problem()) is None


# 4. cache_dir, box_line_search, box_iterations, line_search

@pytest.mark.parametrize("value", [5, b"/tmp", ["/tmp"]])
def test_cache_dir_must_be_a_path(value):
    with pytest.raises(ValueError, match=re.escape(
            "cache_dir: must be a folder path (str or os.PathLike) or None, got "
            f"{type(value).__name__} {value!r}")):
        solve_ilqg(problem(), cache_dir=value)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc: cache_dir is not used")
def test_cache_dir_takes_a_pathlib_path(tmp_path):
    plant = point_mass(0.07)  # a new structure: built into tmp_path
    assert solve_ilqg(problem(plant), cache_dir=tmp_path / "c", compile=True).success
    assert any(f.suffix == ".so" for f in (tmp_path / "c").iterdir())


@pytest.mark.parametrize("name", ["box_line_search", "box_iterations"])
@pytest.mark.parametrize("value", ["x", "6", None, 0, 2.5, np.nan, True])
def test_box_options_must_be_positive_integers(name, value):
    with pytest.raises(ValueError,
                       match=re.escape(f"{name}: must be a positive integer, got {value!r}")):
        solve_ilqg(problem(), **{name: value})


def test_box_options_take_integral_numbers():
    result = solve_ilqg(problem(), box_line_search=np.int64(6), box_iterations=4.0)
    plain = solve_ilqg(problem(), box_line_search=6, box_iterations=4)
    assert result.success and np.array_equal(result.u, plain.u) and result.cost == plain.cost


@pytest.mark.parametrize("value", ["x", [0.5, "a"], [], [2.0]])
def test_line_search_names_the_field_and_the_value(value):
    with pytest.raises(ValueError, match=re.escape(
            f"line_search: step lengths must lie in (0, 1], got {value!r}")):
        solve_ilqg(problem(), line_search=value)


# 5. an empty MFAL_CACHE is the default folder

@pytest.mark.parametrize("value", ["", "  "])
def test_empty_mfal_cache_is_the_default_folder(monkeypatch, tmp_path, value):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("MFAL_CACHE", value)
    assert default_cache_dir() == os.path.join(str(tmp_path), ".cache", "mfal", "ilqg")
    monkeypatch.setenv("MFAL_CACHE", str(tmp_path / "mine"))
    assert default_cache_dir() == str(tmp_path / "mine")
    monkeypatch.delenv("MFAL_CACHE")
    assert default_cache_dir() == os.path.join(str(tmp_path), ".cache", "mfal", "ilqg")


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc: nothing is compiled")
def test_compiled_solve_with_empty_mfal_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("MFAL_CACHE", "")
    plant = point_mass(0.09)  # a new structure: a real build, into the default folder
    result = solve_ilqg(problem(plant), compile=True)
    assert result.success
    folder = pathlib.Path(tmp_path, ".cache", "mfal", "ilqg")
    assert any(f.suffix == ".so" for f in folder.iterdir())
