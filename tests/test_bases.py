"""Value bases: the graph Laplacian against an independent rebuild from its documented rule;
Nystrom reproduces the eigenvectors; polynomial forms; bad input."""

import numpy as np
import pytest
import scipy.linalg
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import cdist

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


# ------------------------------------------------ GraphLaplacian against its documented rule
# Everything below is rebuilt from the docstrings of mfal/bases.py with numpy/scipy only:
# nodes = the reference scaled to [-1, 1]; r_i = distance to node i's k-th nearest other
# node (an off-node point: to its (k+1)-th nearest node); w_ij = exp(-d^2/2s^2) -
# exp(-R^2/2s^2) for d <= R = max(r_i, r_j), else 0; S = D^-1/2 W D^-1/2, mu its largest
# eigenvalues; eigenvectors of unit RMS over the nodes; Nystrom
# phi_e(z) = (1/mu_e) sum_j w_j(z) v_je / sqrt(d(z) d_j).

def _scaled(raw, lo, hi):
    return 2.0 * (raw - lo) / (hi - lo) - 1.0


def _rule_weights(z, nodes, k, s, r_nodes):
    """Edge rule of points ``z`` (P, nz) to the nodes, dense (P, L)."""
    D2 = cdist(z, nodes, "sqeuclidean")
    r_z = np.sqrt(np.sort(D2, axis=1)[:, k])  # column 0 is the point itself at a node
    R2 = np.maximum(r_z[:, None], r_nodes[None]) ** 2
    return np.where(D2 <= R2, np.exp(-D2 / (2 * s**2)) - np.exp(-R2 / (2 * s**2)), 0.0)


def _reference_laplacian(raw, lo, hi, k, s, n):
    nodes = _scaled(raw, lo, hi)
    r = np.sqrt(np.sort(cdist(nodes, nodes, "sqeuclidean"), axis=1)[:, k])
    W = _rule_weights(nodes, nodes, k, s, r)
    d = W.sum(axis=1)
    mu, V = scipy.linalg.eigh(W / np.sqrt(np.outer(d, d)))
    mu, V = mu[::-1][:n], V[:, ::-1][:, :n] * np.sqrt(len(nodes))  # largest first, unit RMS
    return {"nodes": nodes, "r": r, "W": W, "d": d, "mu": mu, "V": V}


def _reference_nystrom(ref, z_raw, lo, hi, k, s, V):
    Wz = _rule_weights(_scaled(z_raw, lo, hi), ref["nodes"], k, s, ref["r"])
    dz = Wz.sum(axis=1)
    assert np.all(dz > 0)  # the test points all reach some node
    return (Wz / np.sqrt(dz)[:, None] / np.sqrt(ref["d"])[None]) @ V / ref["mu"]


# (L, nz, k, kernel_width, n, seed, atol of eigenvectors and features).  Measured worst
# |error| over dense and kd-tree weights: 1.2e-13, 2.3e-12 at the nodes and 6.6e-12 off
# them (n = 60 includes an eigen-gap of 3.7e-5, the LQR tests' basis), 1.5e-13; the
# weights agree to 2.2e-16 and mu to 8.9e-16 (one rounding).
RULE_CASES = [(100, 3, 8, 0.4, 12, 3, 3e-13), (125, 3, 30, 0.6, 60, 0, 1.5e-11),
              (150, 2, 10, 0.3, 20, 5, 4e-13)]


@pytest.mark.parametrize("dense", [True, False])
@pytest.mark.parametrize("L, nz, k, width, n, seed, atol", RULE_CASES)
def test_laplacian_matches_an_independent_build_from_its_documented_rule(
        L, nz, k, width, n, seed, atol, dense):
    rng = np.random.default_rng(seed)
    lo, hi = -rng.uniform(0.5, 3, nz), rng.uniform(0.5, 3, nz)
    raw = rng.uniform(lo, hi, (L, nz))
    basis = GraphLaplacian(n, k=k, kernel_width=width, reference=raw, scale=(lo, hi),
                           constant=True, dense=dense)
    ref = _reference_laplacian(raw, lo, hi, k, width, n)
    np.testing.assert_allclose(basis.nodes, ref["nodes"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(basis.weights_matrix.toarray(), ref["W"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(basis.mu, ref["mu"], rtol=0, atol=3e-15)
    np.testing.assert_allclose(basis.eigenvalues, 1.0 - ref["mu"], rtol=0, atol=3e-15)
    np.testing.assert_allclose(np.sqrt(np.mean(basis.eigenvectors**2, axis=0)), 1.0,
                               rtol=1e-12)
    sign = np.sign(np.sum(ref["V"] * basis.eigenvectors, axis=0))  # eigh's sign is arbitrary
    np.testing.assert_allclose(basis.eigenvectors * sign, ref["V"], rtol=0, atol=atol)
    # features at the nodes and at points inside and up to 10 % outside the box
    z = np.vstack([raw, lo + (hi - lo) * rng.uniform(-0.1, 1.1, (200, nz))])
    phi = basis(z[:, :1], z[:, 1:])
    assert np.all(phi[:, 0] == 1.0)
    np.testing.assert_allclose(phi[:L, 1:] * sign, ref["V"], rtol=0, atol=atol)
    np.testing.assert_allclose(phi[L:, 1:] * sign,
                               _reference_nystrom(ref, z[L:], lo, hi, k, width, ref["V"]),
                               rtol=0, atol=atol)


def test_laplacian_above_2000_nodes_has_the_rule_s_top_eigenpairs():
    # L > 2000 takes the sparse eigensolver (eigsh, random start: results vary per run).
    # Its pairs must be eigenpairs of the independently built S, orthonormal up to the
    # unit-RMS scale, and the n largest: the inertia of S - c I (LDL^T, Sylvester's law)
    # just below mu_n counts exactly n eigenvalues above c.  Measured worst over 6 runs of
    # both weight paths: residual 3.8e-14, V^T V / L - I 1.2e-14, weights 1.1e-16,
    # off-node features 3.6e-15; the top gaps are >= 3.5e-5 (distinct: vectors pinned).
    L, k, width, n = 2001, 10, 0.3, 6
    rng = np.random.default_rng(11)
    lo, hi = -np.ones(2), np.ones(2)
    raw = rng.uniform(lo, hi, (L, 2))
    nodes = _scaled(raw, lo, hi)
    r = np.sqrt(np.sort(cdist(nodes, nodes, "sqeuclidean"), axis=1)[:, k])
    W = _rule_weights(nodes, nodes, k, width, r)
    d = W.sum(axis=1)
    S = W / np.sqrt(np.outer(d, d))
    z = rng.uniform(-1.1, 1.1, (300, 2))
    mus = []
    for dense in (True, False):
        basis = GraphLaplacian(n, k=k, kernel_width=width, reference=raw, scale=(lo, hi),
                               dense=dense)
        V, mu = basis.eigenvectors, basis.mu
        np.testing.assert_allclose(basis.weights_matrix.toarray(), W, rtol=0, atol=1e-15)
        np.testing.assert_allclose(S @ V, V * mu, rtol=0, atol=1e-13)
        np.testing.assert_allclose(V.T @ V / L, np.eye(n), rtol=0, atol=3e-14)
        assert np.all(np.diff(mu) < 0) and mu[0] == pytest.approx(1.0, abs=1.5e-14)
        ref = {"nodes": nodes, "r": r, "d": d, "mu": mu}
        np.testing.assert_allclose(basis(z[:, :1], z[:, 1:]),
                                   _reference_nystrom(ref, z, lo, hi, k, width, V),
                                   rtol=0, atol=1e-14)
        mus.append(mu)
    np.testing.assert_allclose(mus[0], mus[1], rtol=0, atol=3e-14)  # measured 1.5e-14
    _, D, _ = scipy.linalg.ldl(S - (mus[0][-1] - 1e-7) * np.eye(L))  # D: 1x1 and 2x2 blocks
    inertia = scipy.linalg.eigvalsh_tridiagonal(np.diag(D).copy(), np.diag(D, -1).copy())
    assert np.sum(inertia > 0) == n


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
    # the extension is continuous: a move of h changes features by O(h), 5.76 h measured
    # for h = 1e-7 and 1e-9 (a jump would not shrink with h).  Not differentiable at a node
    # (the kNN radius and max(r_z, r_j) kink there: one-sided and central slopes differ by
    # 0.68), so no central-difference check
    z = basis.reference[:10]
    for h in (1e-7, 1e-9):
        d = basis(z[:, :2] + h, z[:, 2:]) - basis(z[:, :2], z[:, 2:])
        assert np.abs(d).max() < 100 * h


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
    with pytest.raises(ValueError, match="^monomials: duplicate monomials make A singular"):
        Polynomial(1, 1, monomials=[(1, 0), (1, 0)])
    with pytest.raises(ValueError, match="^scale: need finite lo < hi in every dimension"):
        GraphLaplacian(3, reference=10, rng=np.random.default_rng(0), scale=([0, 1], [0, 2]))
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="k: must be"):
        GraphLaplacian(3, k=10, reference=10, rng=rng, scale=([0], [1]))
    with pytest.raises(ValueError, match=r"^n_eigenvectors: must be an integer in \[1, L=10\]"):
        GraphLaplacian(11, k=3, reference=10, rng=rng, scale=([0], [1]))
    with pytest.raises(ValueError, match="^rng: a numpy Generator is needed to draw reference"):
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
