"""The per-node box-QP of ILQG's backward pass against scipy's bounded least squares."""

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import cholesky, solve_triangular
from scipy.optimize import lsq_linear

from ocp.ilqg_boxqp import box_qp


def _reference(H, g, lo, hi):
    """argmin 0.5 d'Hd + g'd on the box, as min |R d + R^-T g|^2 with H = R'R (scipy)."""
    R = cholesky(H)  # upper: H = R^T R
    b = -solve_triangular(R, g, trans="T")
    return lsq_linear(R, b, bounds=(lo, hi), method="bvls", tol=1e-14).x


def _box_qp_function(nu, sides, iterations=4, line_search=6):
    H, g, Qux = ca.SX.sym("H", nu, nu), ca.SX.sym("g", nu), ca.SX.sym("Qux", nu, 3)
    lo, hi, start = ca.SX.sym("lo", nu), ca.SX.sym("hi", nu), ca.SX.sym("start", nu)
    k, K, ok = box_qp(H, g, Qux, lo, hi, start, sides, iterations, line_search)
    return ca.Function("qp", [H, g, Qux, lo, hi, start], [k, K, ok])


def _random_cases(nu, count, seed, hard=True):
    """Well-conditioned, nearly singular (condition ~1e6) and small or large H alike (the
    positive-definiteness guards must not misplace a small but valid determinant); only
    well-conditioned, unit-scale ones with ``hard=False``."""
    rng = np.random.default_rng(seed)
    for i in range(count):
        A = rng.normal(size=(nu, nu))
        k = i % 4 if hard else 2
        H = A @ A.T + (1e-6 if k == 1 else 0.05) * np.eye(nu)
        H *= (1e-6, 1.0, 1.0, 1e3)[k] if hard else 1.0
        # g on H's scale: the minimiser is then inside the box as often as on its faces
        g = rng.normal(scale=2.0, size=nu) * ((1e-6, 1.0, 1.0, 1e3)[k] if hard else 1.0)
        lo = -rng.uniform(0.05, 1.5, nu)  # the step d = u_new - u: 0 is always feasible
        hi = rng.uniform(0.05, 1.5, nu)
        yield H, g, rng.normal(size=(nu, 3)), lo, hi


@pytest.mark.parametrize("nu, sides", [
    (2, [(True, True)] * 2),                       # the 5-candidate closed form
    (3, [(True, True), (True, False), (False, True)]),   # active-set enumeration
    (5, [(True, True)] * 5),                       # projected Newton, run to convergence
])
def test_box_qp_is_the_exact_minimiser_with_gains_zeroed_on_clamped_controls(nu, sides):
    # projected Newton runs a fixed number of iterations and halvings (box_iterations and
    # box_line_search, default 4 and 6: from this cold start 12 of the 300 QPs stop short)
    qp = _box_qp_function(nu, sides, *((30, 20) if nu == 5 else (4, 6)))
    faces = set()
    # projected Newton's halvings do not reach the steps a tiny or near-singular H needs
    for H, g, Qux, lo, hi in _random_cases(nu, 300, seed=nu, hard=nu <= 3):
        lo_s = np.where([s[0] for s in sides], lo, -np.inf)
        hi_s = np.where([s[1] for s in sides], hi, np.inf)
        k, K, ok = (np.array(v) for v in qp(H, g, Qux, np.where(np.isinf(lo_s), -1e30, lo_s),
                                            np.where(np.isinf(hi_s), 1e30, hi_s), np.zeros(nu)))
        k = k.ravel()
        ref = _reference(H, g, lo_s, hi_s)
        assert ok.item() == 1
        assert np.all(k >= lo_s - 1e-12) and np.all(k <= hi_s + 1e-12)
        value = lambda d: 0.5 * d @ H @ d + g @ d  # noqa: E731
        assert value(k) <= value(ref) + 1e-10 * (1 + abs(value(ref)))
        assert np.allclose(k, ref, atol=1e-8)
        free = (k > lo_s + 1e-9) & (k < hi_s - 1e-9)
        faces.add(tuple(free))
        assert np.allclose(K[~free], 0.0)
        if free.any():  # the free rows: -H_ff^-1 Qux_f
            Hff = H[np.ix_(free, free)]
            want = -np.linalg.solve(Hff, Qux[free])
            np.testing.assert_allclose(K[free], want, rtol=1e-6, atol=1e-9 * np.abs(want).max())
    if nu <= 3:  # the draws reach interior, edge and corner solutions alike
        assert len(faces) == 2 ** nu


def test_two_control_box_qp_is_finite_when_not_positive_definite():
    """An indefinite H gives ok = 0 and finite values: the pass is regularised, not NaN."""
    qp = _box_qp_function(2, [(True, True)] * 2)
    for H in (np.diag([1.0, -1.0]), np.zeros((2, 2)), np.array([[1.0, 2.0], [2.0, 1.0]])):
        k, K, ok = qp(H, [0.3, -0.2], np.ones((2, 3)), [-1, -1], [1, 1], [0, 0])
        assert ok == 0
        assert np.all(np.isfinite(np.array(k))) and np.all(np.isfinite(np.array(K)))


@pytest.mark.parametrize("g, free", [((-1.0, 0.2), (1, 1)),   # u0 on its bound, zero gradient
                                     ((-3.0, 0.2), (0, 1)),   # pushed outwards: clamped
                                     ((0.0, 0.0), (1, 1))])
def test_a_control_on_its_bound_is_clamped_only_when_pushed_outwards(g, free):
    """Tassa et al.'s rule, as the enumeration and projected Newton apply it: the gains of a
    control that rests on its bound with zero gradient stay."""
    qp = _box_qp_function(2, [(True, True)] * 2)
    lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    if g == (0.0, 0.0):  # the minimiser 0 on the bound itself: a box [0, 1] x [-1, 1]
        lo = np.array([0.0, -1.0])
    Qux = np.arange(6.0).reshape(2, 3) + 1.0
    k, K, _ = (np.array(v) for v in qp(np.eye(2), g, Qux, lo, hi, np.zeros(2)))
    np.testing.assert_allclose(k.ravel(), np.clip(-np.array(g), lo, hi), atol=1e-15)
    np.testing.assert_allclose(K, -Qux * np.array(free)[:, None], atol=1e-15)
