"""Action-value bases ``phi(x, u)`` for LSPIf/LSTDf (paper Section III-C).

Two families share one protocol: ``basis(x (M, nx), u (M, nu)) -> Phi (M, size)``,
vectorised over rows, with ``.size`` and ``.n_inputs = nx + nu``.  Inputs are
rescaled to ``[-1, 1]`` per dimension of ``z = (x, u)`` by a box ``scale = (lo, hi)``.

- :class:`Polynomial`: monomials of the scaled inputs, given explicitly or by a
  total degree.  The paper's LQR basis ``(q^2, qdot^2, u^2, q qdot, q u, qdot u)``
  is :meth:`Polynomial.paper_lqr`.  When every monomial has degree <= 2 in ``u``
  the basis is *quadratic in u* and exposes :meth:`Polynomial.u_quadratic_form`,
  which the greedy step uses for a closed-form ``argmin_u``.
- :class:`GraphLaplacian` (Mahadevan & Maggioni 2007, the paper's [16]): smallest
  eigenvectors of the normalised Laplacian of a symmetrised k-nearest-neighbour
  Gaussian graph over ``L`` reference samples, extended to any point by Nystrom.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from .demonstrations import check_flag, check_numbers, check_real, check_whole

__all__ = ["GraphLaplacian", "Polynomial", "QuadraticInU", "Stacked", "ValueBasis",
           "control_quadratics"]

MIN_NYSTROM_EIGENVALUE = 1e-5  # 1/mu amplifies rounding; beyond 1e5 it reaches 1e-11


def _check_rows(name: str, value, width: int | None = None) -> np.ndarray:
    arr = check_numbers(name, value)
    if arr.ndim != 2:
        raise ValueError(f"{name}: expected a 2-D array (M, dim), got shape {arr.shape}")
    if width is not None and arr.shape[1] != width:
        raise ValueError(f"{name}: expected {width} columns, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(arr.size - np.count_nonzero(np.isfinite(arr)))
        raise ValueError(f"{name}: contains {bad} non-finite value(s) (NaN or inf)")
    return arr


def _check_scale(scale, n: int | None, name: str = "scale") -> tuple[np.ndarray, np.ndarray]:
    try:
        lo, hi = scale
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a pair (lo, hi) of per-dimension bounds") from None
    lo, hi = np.atleast_1d(check_numbers(name, lo)), np.atleast_1d(check_numbers(name, hi))
    if n is not None:
        if lo.ndim != 1 or hi.ndim != 1 or lo.size not in (1, n) or hi.size not in (1, n):
            raise ValueError(f"{name}: expected lo and hi of length {n} (or scalars), got "
                             f"shapes {lo.shape}, {hi.shape}")
        lo, hi = np.broadcast_to(lo, (n,)).copy(), np.broadcast_to(hi, (n,)).copy()
    if lo.shape != hi.shape or lo.ndim != 1:
        raise ValueError(f"{name}: lo and hi must be 1-D of equal length, "
                         f"got {lo.shape}, {hi.shape}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
        # one (lo, hi) pair per dimension reads as lo = the first pair, hi = the second
        hint = (f" (the pair is (lo, hi) of arrays, e.g. ({[0.0] * len(lo)}, {[1.0] * len(lo)}),"
                f" not one (lo, hi) per dimension)" if len(lo) > 1 else "")
        raise ValueError(f"{name}: need finite lo < hi in every dimension, got lo={lo}, "
                         f"hi={hi}{hint}")
    return lo, hi


class ValueBasis:
    """Protocol of a stationary basis ``phi(x, u)``: subclasses implement ``_features``."""

    size: int
    n_inputs: int
    quadratic_in_u: bool = False
    default_ridge: float = 1e-8  # relative ridge LSPIf uses unless told otherwise
    default_clip_values: bool = False  # LSPIf's clip_values unless told otherwise
    unpenalised: tuple = ()  # columns LSPIf's ridge leaves alone (a low-order trend)

    def __init__(self, n_inputs: int, scale: tuple[ArrayLike, ArrayLike]):
        self.n_inputs = int(n_inputs)
        self.lower, self.upper = _check_scale(scale, self.n_inputs)

    def scaled(self, z: np.ndarray) -> np.ndarray:
        """Map ``z = (x, u)`` from the box ``scale`` to ``[-1, 1]`` per dimension."""
        return 2.0 * (z - self.lower) / (self.upper - self.lower) - 1.0

    def inputs(self, x: ArrayLike, u: ArrayLike) -> np.ndarray:
        """Validated, stacked ``z = (x, u)`` (M, n_inputs)."""
        x, u = _check_rows("basis input x", x), _check_rows("basis input u", u)
        if x.shape[0] != u.shape[0]:
            raise ValueError(f"basis inputs: x has {x.shape[0]} rows but u has {u.shape[0]}")
        if x.shape[1] + u.shape[1] != self.n_inputs:
            raise ValueError(f"basis inputs: x ({x.shape[1]} cols) and u ({u.shape[1]} cols) must "
                             f"have {self.n_inputs} columns together")
        return np.hstack([x, u])

    def __call__(self, x: ArrayLike, u: ArrayLike) -> np.ndarray:
        """Features ``Phi`` (M, size) of state-action pairs."""
        return self._features(self.scaled(self.inputs(x, u)))

    def _features(self, zs: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError


class QuadraticInU:
    """``phi_f(x, u) = u^T H_f(x) u + g_f(x)^T u + c_f(x)`` at fixed states, in raw ``u``.

    ``H`` (P, size, nu, nu), ``g`` (P, size, nu), ``c`` (P, size).  For weights
    ``theta`` the action value is ``u^T H u + g^T u + c`` with :meth:`coefficients`.
    """

    def __init__(self, H: np.ndarray, g: np.ndarray, c: np.ndarray):
        self.H, self.g, self.c = H, g, c

    def coefficients(self, theta: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(H (P, nu, nu), g (P, nu), c (P,))`` of ``phi(x, u)^T theta``."""
        theta = np.asarray(theta, float)
        return (np.einsum("pfij,f->pij", self.H, theta), np.einsum("pfi,f->pi", self.g, theta),
                self.c @ theta)

    def values(self, u: ArrayLike, theta: ArrayLike,
               rows: slice | ArrayLike = slice(None)) -> np.ndarray:
        """``phi(x, u)^T theta`` at these states (or the ``rows`` of them) for controls
        ``u``, one row each; theta (size,) or (size, F)."""
        u, theta = np.asarray(u, float), np.asarray(theta, float)
        phi = (np.einsum("pi,pfij,pj->pf", u, self.H[rows], u)
               + np.einsum("pfi,pi->pf", self.g[rows], u) + self.c[rows])
        return phi @ theta


def _monomial_tensors(monomials, k: int):
    """``m_c(s) = s^T Hs_c s + gs_c^T s + cs_c`` for monomials of ``k`` coordinates."""
    C = len(monomials)
    Hs, gs, cs = np.zeros((C, k, k)), np.zeros((C, k)), np.zeros(C)
    for n, m in enumerate(monomials):
        if not m:
            cs[n] = 1.0
        elif len(m) == 1:
            gs[n, m[0]] = 1.0
        else:
            Hs[n, m[0], m[1]] += 0.5
            Hs[n, m[1], m[0]] += 0.5
    return Hs, gs, cs


def control_quadratics(monomials: Sequence[tuple[int, ...]], a: ArrayLike,
                       b: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Monomials of scaled controls ``s = a u + b`` as quadratics in raw ``u``.

    ``monomials``: one tuple of control indices per monomial, ``()`` (1), ``(i,)``
    (``s_i``) or ``(i, j)`` (``s_i s_j``).  ``a``: per-control scales (nu,), or a
    matrix (k, nu) mapping ``u`` to ``k`` coordinates ``s``.  Returns ``H (C, nu, nu)``,
    ``g (C, nu)``, ``c (C,)`` with ``m_c(s) = u^T H_c u + g_c^T u + c_c``.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    A = np.diag(a) if a.ndim == 1 else a   # per-control scales: a diagonal map
    Hs, gs, cs = _monomial_tensors(monomials, A.shape[0])
    H = np.einsum("npq,pi,qj->nij", Hs, A, A)
    g = (2.0 * np.einsum("npq,q->np", Hs, b) + gs) @ A
    return H, g, np.einsum("i,kij,j->k", b, Hs, b) + gs @ b + cs


class GraphLaplacian(ValueBasis):
    """Smallest eigenvectors of a normalised graph Laplacian, extended by Nystrom.

    Graph: nodes are ``L`` reference samples in scaled ``z``-space; ``i ~ j`` when
    ``d_ij <= R_ij = max(r_i, r_j)`` with ``r_i`` the distance to node ``i``'s k-th
    nearest other node (the kNN graph symmetrised by "or"), self-loops included,
    Gaussian weights ``exp(-d^2 / 2 s^2)`` shifted by their value at ``R_ij`` so that
    they fall to 0 at the cut-off (``s = kernel_width``).  The shift makes the
    out-of-sample extension continuous: a plain truncated kNN kernel jumps where
    neighbour sets change, and the greedy ``argmin_u`` exploits such jumps.  With
    ``S = D^-1/2 W D^-1/2`` the Laplacian is ``I - S``; its smallest eigenvalues
    ``lambda`` are ``1 - mu`` for the largest eigenvalues ``mu`` of ``S``.
    Eigenvectors are scaled to unit RMS over the nodes.

    A point ``z`` gets weights ``w_j(z)`` to the nodes by the same rule (its own
    radius ``r_z``: the distance to its (k+1)-th nearest node), degree ``d(z)``, and
    ``phi_e(z) = (1 / mu_e) sum_j w_j(z) v_je / sqrt(d(z) d_j)``: at a node that is
    row ``i`` of ``S V / mu``, i.e. the eigenvector itself.

    Parameters
    ----------
    n_eigenvectors : int
    k : int
        Neighbours per node.
    kernel_width : float
        Gaussian width in scaled units (the box ``scale`` maps to ``[-1, 1]``).
    reference : array (L, nz) or int
        Reference samples in raw ``z = (x, u)``, or their number ``L`` drawn
        uniformly in the box ``scale`` with ``rng``.
    scale : (lo, hi)
        Per-dimension box of ``z``.
    rng : numpy.random.Generator, optional
        Needed when ``reference`` is a number.
    constant : bool
        Prepend a column of ones.
    dense : bool, optional
        Weights from a dense distance matrix (fast for small ``L``; default for
        ``L <= 3000``) or from kd-tree neighbour queries.
    """

    def __init__(self, n_eigenvectors: int, k: int = 10, kernel_width: float = 0.5, *,
                 reference: ArrayLike | int, scale: tuple[ArrayLike, ArrayLike],
                 rng: np.random.Generator | None = None,
                 constant: bool = False, dense: bool | None = None):
        lo, hi = _check_scale(scale, None)
        super().__init__(lo.size, (lo, hi))
        if rng is not None and not isinstance(rng, (np.random.Generator, np.random.RandomState)):
            raise ValueError(f"rng: must be a numpy.random.Generator, e.g. "
                             f"np.random.default_rng(0), got {rng!r}")
        constant = check_flag("constant", constant)
        dense = None if dense is None else check_flag("dense", dense)
        n = check_whole("n_eigenvectors", n_eigenvectors, 1)
        k = check_whole("k", k, 1)
        kernel_width = check_real("kernel_width", kernel_width, positive=True)
        if np.ndim(reference) == 0:
            L = check_whole("reference", reference, 2,
                            need="a sample count must be an integer >= 2")
            if rng is None:
                raise ValueError("rng: a numpy Generator is needed to draw reference samples")
            reference = rng.uniform(self.lower, self.upper, size=(L, self.n_inputs))
        ref = _check_rows("reference", reference, self.n_inputs)
        L = ref.shape[0]
        if not k < L:
            raise ValueError(f"k: must be an integer in [1, L-1] = [1, {L - 1}], got {k}")
        if not n <= L:
            raise ValueError(f"n_eigenvectors: must be an integer in [1, L={L}], got {n}")
        repeats = L - len(np.unique(ref, axis=0))  # k + 1 copies: a k-th neighbour at 0
        duplicates = f"; reference has {repeats} duplicate point(s): remove them" * (repeats > 0)
        self.k, self.kernel_width, self.constant = k, kernel_width, constant
        self.reference = ref
        self.nodes = self.scaled(ref)
        self.tree = cKDTree(self.nodes)
        d, _ = self.tree.query(self.nodes, self.k + 1)
        self.radius = d[:, self.k]  # k-th nearest other node (index 0 is the node itself)
        self.dense = L <= 3000 if dense is None else dense
        W = scipy.sparse.csr_matrix(self._weights(self.nodes))
        W = W.maximum(W.T).tocsr()  # exact symmetry despite rounding
        self.degree = np.asarray(W.sum(axis=1)).ravel()
        if np.any(self.degree <= 0):
            isolated = np.flatnonzero(self.degree <= 0)
            if duplicates and np.any(self.radius[isolated] == 0):
                raise ValueError(f"reference: {isolated.size} node(s) have zero degree: "
                                 f"more than {k} copies of a point put its k-th neighbour at "
                                 f"distance 0, where the shifted weights vanish{duplicates}")
            # the self-loop weight is 1 - exp(-r^2 / 2 s^2): zero only when s >> r
            raise ValueError(f"kernel_width: {isolated.size} node(s) have zero degree: "
                             f"kernel_width={kernel_width:g} is so wide against the neighbour "
                             f"radii (smallest {self.radius[isolated].min():.2e}) that the "
                             f"weights round to 0; use a smaller kernel_width{duplicates}")
        inv_sqrt = 1.0 / np.sqrt(self.degree)
        S = scipy.sparse.diags(inv_sqrt) @ W @ scipy.sparse.diags(inv_sqrt)
        if L <= 2000:
            # full spectrum: LAPACK's subset driver can drop vectors of a degenerate
            # eigenvalue (disconnected graphs give several mu = 1)
            mu, V = scipy.linalg.eigh(S.toarray())
            mu, V = mu[L - n:], V[:, L - n:]
        else:
            mu, V = scipy.sparse.linalg.eigsh(S, k=n, which="LA")
        if V.shape != (L, n):
            raise ValueError(f"GraphLaplacian: eigensolver returned {V.shape[1]} of {n} vectors")
        order = np.argsort(-mu)
        mu, V = mu[order], V[:, order]
        if np.any(np.abs(mu) < MIN_NYSTROM_EIGENVALUE):
            small = mu[np.argmin(np.abs(mu))]  # the offending one (mu.min() may be -0.01)
            raise ValueError(f"n_eigenvectors: eigenvalue {small:.2e} of D^-1/2 W D^-1/2 is "
                             f"below {MIN_NYSTROM_EIGENVALUE} in magnitude; Nystrom divides by "
                             f"it, amplifying rounding: use fewer eigenvectors or a wider "
                             f"kernel{duplicates}")
        V = V * np.sign(V[np.argmax(np.abs(V), axis=0), np.arange(n)])  # deterministic sign
        self.mu = mu
        self.eigenvalues = 1.0 - mu        # of the normalised Laplacian, ascending
        self.eigenvectors = V * np.sqrt(L)  # unit RMS over the nodes
        self.n_eigenvectors = n
        self.size = n + int(self.constant)
        self.weights_matrix = W

    # Least-squares backups with this basis can grow geometrically over 25 steps
    # (wrist: 1 draw in 10 off by 10-40x); clipping to the data's cost bounds removes
    # that (benchmarks/results/wrist_value_accuracy.md).
    default_clip_values = True

    def __repr__(self) -> str:
        return (f"GraphLaplacian(n_eigenvectors={self.n_eigenvectors}, k={self.k}, "
                f"kernel_width={self.kernel_width}, L={len(self.nodes)}, constant={self.constant})")

    def _weights(self, zs: np.ndarray):
        """Weights (P, L) of scaled points to the nodes; dense for small graphs."""
        return self._weights_dense(zs) if self.dense else self._weights_sparse(zs)

    def _weights_dense(self, zs: np.ndarray) -> np.ndarray:
        """:meth:`_weights_sparse`'s rule on a dense (P, L) distance matrix (small ``L``)."""
        D2 = cdist(zs, self.nodes, "sqeuclidean")
        R2 = np.maximum(np.partition(D2, self.k, axis=1)[:, self.k, None], self.radius[None] ** 2)
        rows, cols = np.nonzero(D2 <= R2)
        W = np.zeros_like(D2)
        two_s2 = 2.0 * self.kernel_width**2
        W[rows, cols] = np.maximum(np.exp(-D2[rows, cols] / two_s2)
                                   - np.exp(-R2[rows, cols] / two_s2), 0.0)
        return W

    def _weights_sparse(self, zs: np.ndarray) -> scipy.sparse.csr_matrix:
        """Sparse (P, L) weights of scaled points to the nodes by the graph's edge rule.

        ``w_j(z) = exp(-d^2 / 2 s^2) - exp(-R^2 / 2 s^2)`` for ``d <= R = max(r_z, r_j)``,
        else 0, with ``r_z`` the distance to the (k+1)-th nearest node.  ``r_z`` is
        continuous in ``z`` and equals ``r_i`` at node ``i`` (itself the first
        neighbour), so the weights are continuous and reproduce the graph at the nodes.
        """
        P, L, k = zs.shape[0], len(self.nodes), self.k
        d, idx = self.tree.query(zs, k + 1)
        r_z = d[:, k]
        rows, cols, dist = [np.repeat(np.arange(P), k + 1)], [idx.ravel()], [d.ravel()]
        # nodes that have z within their own radius r_j (the "or" of the symmetrisation)
        pairs = cKDTree(zs).sparse_distance_matrix(self.tree, float(self.radius.max()),
                                                   output_type="ndarray")
        rev = pairs["v"] <= self.radius[pairs["j"]]
        rows.append(pairs["i"][rev])
        cols.append(pairs["j"][rev])
        dist.append(pairs["v"][rev])
        rows, cols, dist = (np.concatenate(a) for a in (rows, cols, dist))
        _, first = np.unique(rows.astype(np.int64) * L + cols, return_index=True)
        rows, cols, dist = rows[first], cols[first], dist[first]
        R = np.maximum(r_z[rows], self.radius[cols])
        two_s2 = 2.0 * self.kernel_width**2
        w = np.maximum(np.exp(-dist**2 / two_s2) - np.exp(-R**2 / two_s2), 0.0)
        return scipy.sparse.csr_matrix((w, (rows, cols)), shape=(P, L))

    def _features(self, zs: np.ndarray, chunk: int = 8192) -> np.ndarray:
        out = np.empty((zs.shape[0], self.size))
        scaled_v = self.eigenvectors / np.sqrt(self.degree)[:, None] / self.mu[None]
        c = int(self.constant)
        out[:, :c] = 1.0
        for s in range(0, zs.shape[0], chunk):
            Wz = self._weights(zs[s:s + chunk])
            dz = np.asarray(Wz.sum(axis=1)).ravel()
            with np.errstate(divide="ignore"):
                inv = np.where(dz > 0, 1.0 / np.sqrt(dz), 0.0)  # far points: weights underflow
            out[s:s + chunk, c:] = (np.asarray(Wz @ scaled_v).reshape(-1, scaled_v.shape[1])
                                    * inv[:, None])
        return out


class Stacked(ValueBasis):
    """Columns of several bases side by side, e.g. a graph Laplacian plus low-order monomials.

    Laplacian eigenvectors are flat at the edge of the sampled region (their
    normal derivative vanishes there), so a trend such as ``-w2 qdot(T)`` is
    under-represented near the edge; a few global monomials carry it.
    """

    def __init__(self, *bases: ValueBasis):
        if len(bases) < 1:
            raise ValueError("Stacked: needs at least one basis")
        odd = [type(b).__name__ for b in bases if not isinstance(b, ValueBasis)]
        if odd:
            raise ValueError(f"Stacked: every part must be a ValueBasis, got {', '.join(odd)}")
        n = {b.n_inputs for b in bases}
        if len(n) != 1:
            raise ValueError(f"Stacked: bases take different input sizes {sorted(n)}")
        self.bases = tuple(bases)
        self.n_inputs = n.pop()
        self.lower, self.upper = bases[0].lower, bases[0].upper
        self.size = sum(b.size for b in bases)
        self.quadratic_in_u = all(b.quadratic_in_u for b in bases)
        self.default_ridge = max(b.default_ridge for b in bases)
        self.default_clip_values = any(b.default_clip_values for b in bases)
        offsets = np.cumsum([0] + [b.size for b in bases])
        self.unpenalised = tuple(int(o + c) for o, b in zip(offsets, bases) for c in b.unpenalised)

    def __repr__(self) -> str:
        return "Stacked(" + ", ".join(map(repr, self.bases)) + ")"

    def __call__(self, x: ArrayLike, u: ArrayLike) -> np.ndarray:
        """Features ``Phi`` (M, size): the parts' columns side by side."""
        return np.hstack([b(x, u) for b in self.bases])

    def _features(self, zs: np.ndarray) -> np.ndarray:
        # zs is scaled by the first basis' box; each part rescales by its own
        z = self.lower + (np.asarray(zs) + 1.0) * (self.upper - self.lower) / 2.0
        return np.hstack([b._features(b.scaled(z)) for b in self.bases])

    def u_quadratic_form(self, x: ArrayLike) -> QuadraticInU:
        """The parts' quadratic forms in ``u`` at states ``x``, features side by side."""
        forms = [b.u_quadratic_form(x) for b in self.bases]
        return QuadraticInU(*(np.concatenate([getattr(f, a) for f in forms], axis=1)
                              for a in ("H", "g", "c")))


# Polynomial lives in its own module; re-exported here, the bases' one address.
from .polynomial import Polynomial  # noqa: E402
