"""The compiled 2-D box QP of the greedy step: numpy's results bit for bit, or numpy itself."""

import shutil
import subprocess

import numpy as np
import pytest

import mfal.compiled_box_qp as compiled_box_qp
from mfal.greedy import GreedyStep, _box_qp_2d
from mfal.product_basis import GaussianGrid, QuadraticInControls

needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


def _cases(seed, count=300):
    """Rows of every kind: indefinite, zero and subnormal or huge curvature, a skew H,
    non-finite coefficients, down to a single row."""
    rng = np.random.default_rng(seed)
    for trial in range(count):
        P = int(rng.integers(1, 700))
        H = rng.normal(size=(P, 2, 2)) * rng.choice([1e-300, 1e-3, 1.0, 10.0, 1e300],
                                                   size=(P, 1, 1))
        if trial % 5 == 0:
            H[:, 0, 0] = 0.0
        if trial % 7 == 0:
            H[::3] = 0.0
        if trial % 9 == 0:
            H[:, 0, 1] = -H[:, 1, 0]
        g = rng.normal(size=(P, 2)) * rng.choice([1e-3, 1.0, 1e200], size=(P, 1))
        c = rng.normal(size=P)
        if trial % 11 == 0:
            H[0, 1, 0] = np.nan
            g[min(1, P - 1), 0] = np.inf
            c[min(2, P - 1)] = -np.inf
        if trial % 13 == 0:  # finite, but 2 b overflows: the corner (lo, lo) evaluates to NaN
            H[-1, 0, 1] = H[-1, 1, 0] = -1e308
            H[0, 0, 0] = H[0, 1, 1] = 1e308  # finite coefficients whose sum overflows
        yield H, g, c


def _bits(v):
    """The array's bits (NaN payloads and the sign of zero included)."""
    return np.ascontiguousarray(v).view(np.uint64)


@needs_gcc
def test_compiled_kernel_equals_numpy_bit_for_bit():
    assert compiled_box_qp.compiled() is not None
    lower, upper = np.array([0.0, -1.0]), np.array([1.0, 2.0])
    kinds = set()
    for H, g, c in _cases(seed=1):
        u_np, q_np = _box_qp_2d(H, g, c, lower, upper)
        u_c, q_c = compiled_box_qp.box_qp_2d(H, g, c, lower, upper)
        np.testing.assert_array_equal(_bits(u_c), _bits(u_np))  # every bit, -0.0 and NaN too
        np.testing.assert_array_equal(_bits(q_c), _bits(q_np))
        kinds.update(np.isnan(q_np).tolist())
    assert kinds == {True, False}  # both finite and non-finite rows were compared


def test_a_nan_candidate_never_wins_and_huge_finite_rows_are_solved():
    """A corner whose value is NaN (2 b overflows) loses; finite coefficients whose sum
    would overflow still give a minimum (only non-finite ones give NaN)."""
    lower, upper = np.array([0.0, -1.0]), np.array([1.0, 2.0])
    H = np.array([[[1.0, -1e308], [-1e308, 1.0]], [[1e308, 0.0], [0.0, 1e308]]])
    g, c = np.array([[0.0, 0.0], [-1e307, 0.0]]), np.zeros(2)
    solvers = [_box_qp_2d] + ([compiled_box_qp.box_qp_2d] if compiled_box_qp.compiled()
                              else [])
    for solve in solvers:
        u, q = solve(H, g, c, lower, upper)
        assert not np.isnan(q).any() and not np.isnan(u).any()
        assert q[0] == -np.inf  # u1 > 0 with b = -1e308 is unbounded below in float
        # a c - b^2 overflows there, so the interior point is lost: a feasible point, not NaN
        assert np.isfinite(q[1]) and np.all((u[1] >= lower) & (u[1] <= upper))


@needs_gcc
def test_the_greedy_step_takes_the_compiled_kernel_and_its_actions_are_numpys():
    basis = QuadraticInControls(GaussianGrid(([-1, -2], [1, 2]), 4, 1.0), 2,
                                control_state_basis=GaussianGrid(([-1, -2], [1, 2]), 3, 1.0))
    states = np.random.default_rng(0).uniform([-1, -2], [1, 2], size=(300, 2))
    step = GreedyStep(basis, states, [0.0, 0.0], [1.0, 1.0])
    assert step._box_qp is compiled_box_qp.box_qp_2d
    theta = np.random.default_rng(1).normal(size=basis.size)
    u, _, q = step(theta, features=False)
    u_np, q_np = _box_qp_2d(*step.form.coefficients(theta), step.lower, step.upper)
    np.testing.assert_array_equal(u, u_np)
    np.testing.assert_array_equal(q, q_np)


def test_without_gcc_it_warns_once_and_numpy_serves(monkeypatch):
    import ocp.ilqg_gcc as gcc_layer

    def no_gcc(*args, **kwargs):
        raise FileNotFoundError("gcc")

    monkeypatch.setattr(gcc_layer, "build_library", no_gcc)
    monkeypatch.setattr(compiled_box_qp, "_KERNEL", [])
    with pytest.warns(UserWarning, match="^greedy step: the compiled 2-D box QP is unavailable"):
        assert compiled_box_qp.compiled() is None
    assert compiled_box_qp.compiled() is None  # no second build, no second warning
    basis = QuadraticInControls(GaussianGrid(([-1, -2], [1, 2]), 3, 1.0), 2)
    step = GreedyStep(basis, np.zeros((4, 2)), [0.0, 0.0], [1.0, 1.0])
    assert step._box_qp is _box_qp_2d


def test_a_failed_build_is_numpy_too(monkeypatch):
    import ocp.ilqg_gcc as gcc_layer

    def broken(*args, **kwargs):
        raise subprocess.CalledProcessError(1, ["gcc"], stderr=b"internal compiler error")

    monkeypatch.setattr(gcc_layer, "build_library", broken)
    monkeypatch.setattr(compiled_box_qp, "_KERNEL", [])
    with pytest.warns(UserWarning, match="internal compiler error"):
        assert compiled_box_qp.compiled() is None
