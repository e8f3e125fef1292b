"""Value bases: Nystrom reproduces the graph's eigenvectors; polynomial forms; bad input."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from mfal.bases import GraphLaplacian, Polynomial


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), L=st.integers(20, 150), nz=st.integers(1, 4),
       k=st.integers(2, 15), width=st.floats(0.05, 2.0), n=st.integers(1, 15),
       constant=st.booleans(), dense=st.booleans())
def test_nystrom_reproduces_eigenvectors_at_nodes(seed, L, nz, k, width, n, constant, dense):
    rng = np.random.default_rng(seed)
    lo, hi = -rng.uniform(0.5, 3, nz), rng.uniform(0.5, 3, nz)
    try:
        basis = GraphLaplacian(n, k=k, kernel_width=width, reference=L, rng=rng,
                               scale=(lo, hi), constant=constant, dense=dense)
    except ValueError as err:  # an eigenvalue too small to divide by: refused, not wrong
        assume("below 1e-05" not in str(err))
        raise
    ref = basis.reference
    split = max(nz - 1, 1) if nz > 1 else 0
    x, u = (ref[:, :split], ref[:, split:]) if split else (ref[:, :0], ref)
    phi = basis(x, u)
    np.testing.assert_allclose(phi[:, int(constant):], basis.eigenvectors, rtol=0, atol=1e-10)
    if constant:
        assert np.all(phi[:, 0] == 1.0)


def test_laplacian_eigenpairs_and_continuity():
    rng = np.random.default_rng(3)
    basis = GraphLaplacian(12, k=8, kernel_width=0.4, reference=100, rng=rng,
                           scale=([-1, -1, 0], [1, 1, 2]))
    lam = basis.eigenvalues
    assert lam[0] == pytest.approx(0.0, abs=1e-10) and np.all(np.diff(lam) >= -1e-12)
    assert np.all(lam < 2.0)
    # eigenvectors of the normalised Laplacian: (I - D^-1/2 W D^-1/2) v = lambda v
    W = basis.weights_matrix.toarray()
    np.testing.assert_allclose(W, W.T, atol=0)
    s = 1 / np.sqrt(basis.degree)
    lap = np.eye(100) - s[:, None] * W * s[None]
    np.testing.assert_allclose(lap @ basis.eigenvectors, basis.eigenvectors * lam, atol=1e-10)
    # the extension is continuous: a 1e-7 move changes features by O(1e-7)
    z = basis.reference[:10]
    d = basis(z[:, :2] + 1e-7, z[:, 2:]) - basis(z[:, :2], z[:, 2:])
    assert np.abs(d).max() < 1e-4


def test_polynomial_paper_lqr_monomials():
    basis = Polynomial.paper_lqr(scale=([-2, -4, -8], [2, 4, 8]))
    x, u = np.array([[1.0, 2.0]]), np.array([[-4.0]])
    q, qd, uu = 0.5, 0.5, -0.5  # scaled
    np.testing.assert_allclose(basis(x, u)[0], [q * q, qd * qd, uu * uu, q * qd, q * uu, qd * uu])
    assert basis.size == 6 and basis.quadratic_in_u


def test_polynomial_degree_counts_and_u_cap():
    assert Polynomial(2, 1, degree=2).size == 10          # C(3 + 2, 2)
    capped = Polynomial(2, 2, degree=4, max_u_degree=2)
    assert capped.quadratic_in_u and not Polynomial(2, 2, degree=3).quadratic_in_u
    assert np.all(capped.exponents[:, 2:].sum(axis=1) <= 2)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_u_quadratic_form_reproduces_features(seed):
    rng = np.random.default_rng(seed)
    basis = Polynomial(2, 2, degree=3, max_u_degree=2, scale=([-1, -2, 0, 0], [1, 3, 1, 2]))
    x, u = rng.uniform(-2, 2, (50, 2)), rng.uniform(0, 2, (50, 2))
    theta = rng.normal(size=basis.size)
    H, g, c = basis.u_quadratic_form(x).coefficients(theta)
    q = np.einsum("pi,pij,pj->p", u, H, u) + np.einsum("pi,pi->p", g, u) + c
    np.testing.assert_allclose(q, basis(x, u) @ theta, rtol=1e-10, atol=1e-10)


def test_bad_inputs_raise_clear_errors():
    basis = Polynomial.paper_lqr()
    with pytest.raises(ValueError, match="3 columns"):
        basis(np.zeros((4, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="x has 4 rows but u has 3"):
        basis(np.zeros((4, 2)), np.zeros((3, 1)))
    with pytest.raises(ValueError, match="non-finite"):
        basis(np.array([[np.nan, 0.0]]), np.zeros((1, 1)))
    with pytest.raises(ValueError, match="2-D"):
        basis(np.zeros(2), np.zeros(1))
    with pytest.raises(ValueError, match="degree > 2 in u"):
        Polynomial(1, 1, degree=3).u_quadratic_form(np.zeros((1, 1)))
    with pytest.raises(ValueError, match="exactly one of"):
        Polynomial(1, 1)
    with pytest.raises(ValueError, match="duplicate"):
        Polynomial(1, 1, monomials=[(1, 0), (1, 0)])
    with pytest.raises(ValueError, match="scale"):
        GraphLaplacian(3, reference=10, rng=np.random.default_rng(0), scale=([0, 1], [0, 2]))
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="k: must be"):
        GraphLaplacian(3, k=10, reference=10, rng=rng, scale=([0], [1]))
    with pytest.raises(ValueError, match="n_eigenvectors"):
        GraphLaplacian(11, k=3, reference=10, rng=rng, scale=([0], [1]))
    with pytest.raises(ValueError, match="rng"):
        GraphLaplacian(3, k=3, reference=10, scale=([0], [1]))
    with pytest.raises(ValueError, match="reference: expected 2 columns"):
        GraphLaplacian(3, k=3, reference=np.zeros((10, 3)), scale=([0, 0], [1, 1]))


def test_dense_and_kdtree_weights_agree():
    rng = np.random.default_rng(4)
    kw = dict(n_eigenvectors=10, k=7, kernel_width=0.3, reference=rng.uniform(-1, 1, (80, 3)),
              scale=(-np.ones(3), np.ones(3)))
    dense, tree = GraphLaplacian(**kw, dense=True), GraphLaplacian(**kw, dense=False)
    z = rng.uniform(-1.2, 1.2, (500, 3))
    np.testing.assert_allclose(dense(z[:, :2], z[:, 2:]), tree(z[:, :2], z[:, 2:]), atol=1e-12)


def test_stacked_basis_concatenates_columns_and_quadratic_forms():
    from mfal.bases import Stacked
    rng = np.random.default_rng(6)
    box = ([-1, -1, 0, 0], [1, 1, 1, 1])
    a, b = Polynomial(2, 2, degree=1, scale=box), Polynomial(2, 2, degree=2, scale=box)
    both = Stacked(a, b)
    x, u = rng.uniform(-1, 1, (20, 2)), rng.uniform(0, 1, (20, 2))
    np.testing.assert_array_equal(both(x, u), np.hstack([a(x, u), b(x, u)]))
    assert both.size == a.size + b.size and both.quadratic_in_u
    theta = rng.normal(size=both.size)
    H, g, c = both.u_quadratic_form(x).coefficients(theta)
    q = np.einsum("pi,pij,pj->p", u, H, u) + np.einsum("pi,pi->p", g, u) + c
    np.testing.assert_allclose(q, both(x, u) @ theta, atol=1e-12)
    lap = GraphLaplacian(5, k=5, reference=30, rng=rng, scale=box)
    assert not Stacked(lap, a).quadratic_in_u
    with pytest.raises(ValueError, match="different input sizes"):
        Stacked(a, Polynomial.paper_lqr())


def test_nystrom_refusal_names_the_offending_eigenvalue():
    # this draw's 110 largest mu include 6.5e-6 and negative ones near -0.01; the message
    # must quote the one below the bound, not the most negative
    rng = np.random.default_rng(23)
    with pytest.raises(ValueError, match="n_eigenvectors") as info:
        GraphLaplacian(110, k=30, kernel_width=0.6, reference=125, rng=rng,
                       scale=([-3, -3, -3], [3, 3, 3]))
    quoted = float(str(info.value).split("eigenvalue ")[1].split(" ")[0])
    assert abs(quoted) < 1e-5
