"""Action-value bases quadratic in the controls: ``phi(x, u) = psi(x) (x) m(u)``.

A state basis ``psi(x)`` (S columns) times the monomials of ``u`` up to degree 2,
``m(u) = (1, u_i, u_i u_j)``: for ``nu = 2`` that is ``(1, u1, u2, u1^2, u1 u2,
u2^2)``, ``S * 6`` columns.  Every action value ``phi(x, u)^T theta`` is then a
quadratic in ``u`` whose coefficients are arbitrary functions of the state, so
the greedy step (paper eq. 10) is an exact box QP per state
(:func:`mfal.greedy.box_qp_argmin`) instead of a search over candidates.

Why this helps on the wrist (``benchmarks/results/wrist_value_accuracy.md``): a
generic basis over the 4-D state-action space fits ``Q`` to a few per cent of its
range, and the ``u``-dependent part that decides the argmin is smaller than that,
so the greedy step follows fit noise.  Here the 2-D state gets the resolution
(600 samples are dense in 2-D), and the ``u``-dependence has an explicit,
low-order form.  Nothing about the dynamics is assumed beyond smoothness in
``u``; the basis is built from the data's box alone.

State bases: :class:`GaussianGrid` (constant, linear terms and Gaussian bumps on
a regular grid), or any :class:`mfal.bases.ValueBasis` over the state alone (e.g.
a :class:`mfal.bases.GraphLaplacian` on reference states).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from .bases import QuadraticInU, ValueBasis, _check_rows, _check_scale, control_quadratics

__all__ = ["GaussianGrid", "QuadraticInControls"]


class GaussianGrid(ValueBasis):
    """State features: ``1``, the scaled state ``s`` and Gaussian bumps on a grid.

    The box ``scale`` maps to ``s in [-1, 1]``; ``points`` centres per dimension
    span it, each bump ``exp(-|(s - c) / h|^2 / 2)`` with ``h = width * spacing``.
    The linear terms carry trends beyond the box, where the bumps vanish (next
    states of random actions often leave the sampled box).

    Parameters
    ----------
    scale : (lo, hi)
        Per-dimension box of the state.
    points : int or sequence of int
        Grid points per dimension (>= 2).
    width : float
        Bump width relative to the grid spacing.
    linear : bool
        Include the scaled state itself (after the constant).
    """

    def __init__(self, scale: tuple[ArrayLike, ArrayLike], points: int | Sequence[int] = 6,
                 width: float = 1.0, *, linear: bool = True):
        lo, hi = _check_scale(scale, None)
        super().__init__(lo.size, (lo, hi))
        if np.ndim(points) > 1 or np.size(points) not in (1, self.n_inputs):
            raise ValueError(f"points: expected one count or {self.n_inputs} (one per "
                             f"dimension of the box), got {points}")
        pts = np.broadcast_to(np.asarray(points), (self.n_inputs,))
        if np.any(pts != np.round(pts)) or np.any(pts < 2):
            raise ValueError(f"points: need integers >= 2 per dimension, got {points}")
        if not (np.isfinite(width) and width > 0):
            raise ValueError(f"width: must be positive and finite, got {width}")
        axes = [np.linspace(-1.0, 1.0, int(p)) for p in pts]
        self.centres = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, self.n_inputs)
        self.bandwidth = float(width) * 2.0 / (pts.astype(float) - 1.0)
        self.points, self.width, self.linear = (tuple(int(p) for p in pts), float(width),
                                                bool(linear))
        self.size = 1 + self.n_inputs * self.linear + len(self.centres)
        self.trend = tuple(range(1 + self.n_inputs * self.linear))  # constant and linear columns

    def __repr__(self) -> str:
        return f"GaussianGrid(points={self.points}, width={self.width}, linear={self.linear})"

    def _features(self, zs: np.ndarray) -> np.ndarray:
        d2 = np.sum(((zs[:, None, :] - self.centres[None]) / self.bandwidth) ** 2, axis=2)
        parts = [np.ones((zs.shape[0], 1))] + ([zs] if self.linear else []) + [np.exp(-0.5 * d2)]
        return np.hstack(parts)


def _check_map(control_map, nu: int) -> tuple[np.ndarray, np.ndarray]:
    """``(A (k, nu), center (nu,))``, finite, with ``1 <= k <= nu`` and full row rank."""
    try:
        A, center = control_map
    except (TypeError, ValueError):
        raise ValueError("control_map: expected a pair (A, center)") from None
    A = np.atleast_2d(np.asarray(A, dtype=float))
    center = np.asarray(center, dtype=float).ravel()
    if A.ndim != 2 or A.shape[1] != nu or not 1 <= A.shape[0] <= nu or center.size != nu:
        raise ValueError(f"control_map: A must be (k, {nu}) with 1 <= k <= {nu} and center "
                         f"({nu},); got {A.shape} and {center.shape}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(center))):
        raise ValueError("control_map: contains NaN or inf")
    if np.linalg.matrix_rank(A) < A.shape[0]:
        raise ValueError("control_map: A must have full row rank")
    return A, center


def _control_monomials(nu: int) -> list[tuple[int, ...]]:
    """Index tuples of ``m(u)``: ``()``, ``(i,)``, ``(i, j)`` with ``i <= j``."""
    return ([()] + [(i,) for i in range(nu)]
            + list(itertools.combinations_with_replacement(range(nu), 2)))


class QuadraticInControls(ValueBasis):
    """``phi(x, u) = psi(x) (x) (1, u_i, u_i u_j)``, exactly quadratic in raw ``u``.

    Parameters
    ----------
    state_basis : ValueBasis
        ``psi`` over the state alone (``n_inputs = nx``), e.g. :class:`GaussianGrid`.
    nu : int
        Number of controls.
    control_scale : (lo, hi), optional
        Box of the controls, mapped to ``[0, 1]`` inside ``m(u)``; default ``[0, 1]``
        (raw ``u``).  The ridge acts on these coordinates: on the wrist, ``[0, 1]``
        gave less than half the value error of ``[-1, 1]`` (0.06 against 0.14, trend
        unpenalised).  With ``control_map`` the monomials are of the mapped controls
        instead.
    penalise_trend : bool
        Whether LSPIf's ridge also shrinks the state basis' ``trend`` columns (its
        constant and linear terms) times every control monomial.  Leaving them
        unpenalised lowers the wrist's value error at ``w*`` (0.081 to 0.060) but
        doubles the MF-MWAL weight error (0.145 to 0.326, 10 trials): the ridge's
        shrinkage partly offsets the greedy policy's deficit, and MWAL's fixed point
        depends on the relative errors of the features, not their size.

    control_state_basis : ValueBasis, optional
        A separate state basis ``psi_u`` for the terms that depend on ``u``:
        ``phi = (psi(x), psi_u(x) (x) (u_i, u_i u_j))``.  A coarser ``psi_u`` than
        ``psi`` gives the greedy step's quadratic in ``u`` fewer coefficients to
        estimate while the value part keeps its resolution (wrist:
        ``benchmarks/results/wrist_mf_structure.md``).

    control_map : (A, center), optional
        Monomials of ``s = A (u - center)`` (``A`` (k, nu)) instead of the box-scaled
        controls, with the cross terms ``s_i s_j`` scaled by ``sqrt(2)``: then the ridge
        on the monomials' coefficients is the Frobenius norm of the quadratic form and
        invariant under rotations of ``s``.  With ``A`` a whitening of the recorded
        controls (:func:`mfal.channels.control_whitening`) the fit does not depend on
        how the recorded channels mix the actuators: two invertible mixings of the
        same activations give the same ``Q`` (see :mod:`mfal.channels` for what else
        the oracle needs).  ``control_scale`` is then only the basis' input box (raw
        ``u``); the ridge acts on ``s``.

    Columns are ordered state-major: column ``s * len(m) + c`` is ``psi_s m_c``;
    with ``control_state_basis`` the ``S`` columns of ``psi`` come first, then
    ``psi_u`` state-major over the monomials without the constant.
    """

    quadratic_in_u = True
    default_ridge = 2e-2       # benchmarks/results/wrist_value_accuracy.md, wrist_mf_mwal.md
    default_clip_values = True

    def __init__(self, state_basis: ValueBasis, nu: int,
                 control_scale: tuple[ArrayLike, ArrayLike] | None = None, *,
                 penalise_trend: bool = True, control_state_basis: ValueBasis | None = None,
                 control_map: tuple[ArrayLike, ArrayLike] | None = None):
        for name, b in (("state_basis", state_basis), ("control_state_basis",
                                                        control_state_basis or state_basis)):
            if not isinstance(b, ValueBasis):
                raise ValueError(f"{name}: expected a ValueBasis, got {type(b).__name__}")
        if control_state_basis is not None and (
                control_state_basis.n_inputs != state_basis.n_inputs
                or not (np.array_equal(control_state_basis.lower, state_basis.lower)
                        and np.array_equal(control_state_basis.upper, state_basis.upper))):
            raise ValueError("control_state_basis: must take the same states over the same box "
                             "as state_basis")
        if int(nu) != nu or nu < 1:
            raise ValueError(f"nu: must be a positive integer, got {nu}")
        nu = int(nu)
        ulo, uhi = _check_scale(control_scale if control_scale is not None
                                else (np.zeros(nu), np.ones(nu)), nu, "control_scale")
        self.state_basis, self.nx, self.nu = state_basis, state_basis.n_inputs, nu
        super().__init__(self.nx + nu, (np.r_[state_basis.lower, ulo],
                                        np.r_[state_basis.upper, uhi]))
        self.control_map = None if control_map is None else _check_map(control_map, nu)
        k = nu if control_map is None else self.control_map[0].shape[0]
        self.monomials = _control_monomials(k)
        C = len(self.monomials)
        if self.control_map is None:
            scale = 1.0 / (uhi - ulo)                           # s = scale u + shift in [0, 1]
            self._control_form = control_quadratics(self.monomials, scale, -scale * ulo)
            self._weight = None
        else:
            A, center = self.control_map
            self._weight = np.array([np.sqrt(2.0) if len(m) == 2 and m[0] != m[1] else 1.0
                                     for m in self.monomials])
            H, g, c = control_quadratics(self.monomials, A, -A @ center)
            self._control_form = (H * self._weight[:, None, None], g * self._weight[:, None],
                                  c * self._weight)
        self.control_state_basis = control_state_basis
        self.penalise_trend = bool(penalise_trend)
        trend = () if penalise_trend else getattr(state_basis, "trend", ())
        if control_state_basis is None:
            self.size = state_basis.size * C
            self.unpenalised = tuple(s * C + c for s in trend for c in range(C))
        else:
            S0 = state_basis.size
            self.size = S0 + control_state_basis.size * (C - 1)
            trend_u = () if penalise_trend else getattr(control_state_basis, "trend", ())
            self.unpenalised = tuple(trend) + tuple(S0 + s * (C - 1) + c for s in trend_u
                                                    for c in range(C - 1))

    def __repr__(self) -> str:
        extra = ("" if self.control_state_basis is None
                 else f", control_state_basis={self.control_state_basis!r}")
        if self.control_map is not None:
            extra += f", control_map=(A {self.control_map[0].shape}, center)"
        return (f"QuadraticInControls({self.state_basis!r}, nu={self.nu}, "
                f"penalise_trend={self.penalise_trend}{extra})")

    def _state_features(self, zs: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """``psi`` and ``psi_u`` (``None`` without a separate basis) at scaled states."""
        psi = self.state_basis._features(zs)
        if self.control_state_basis is None:
            return psi, None
        return psi, self.control_state_basis._features(zs)

    def _monomials(self, s: np.ndarray) -> np.ndarray:
        """``m(s)`` (P, C) for scaled controls ``s`` (in [0, 1] over the box, or mapped)."""
        # s_i s_j by one product (as np.prod of the pair), the constant as ones
        m = np.stack([np.ones(len(s)) if not c else s[:, c[0]] if len(c) == 1
                      else s[:, c[0]] * s[:, c[1]] for c in self.monomials], axis=1)
        return m if self._weight is None else m * self._weight

    def _product(self, psi: np.ndarray, s: np.ndarray, psi_u: np.ndarray | None = None
                 ) -> np.ndarray:
        """``psi (x) m(s)`` (P, size) for state features psi and scaled controls s
        (``(psi, psi_u (x) m(s)[1:])`` with a separate control state basis)."""
        m = self._monomials(s)
        if psi_u is None:
            return (psi[:, :, None] * m[:, None, :]).reshape(len(s), -1)
        return np.hstack([psi, (psi_u[:, :, None] * m[:, None, 1:]).reshape(len(s), -1)])

    def _unit_controls(self, u) -> np.ndarray:
        """Raw controls mapped to ``[0, 1]`` over the control box (or by ``control_map``)."""
        if self.control_map is not None:
            A, center = self.control_map
            return (np.asarray(u, float) - center) @ A.T
        return ((np.asarray(u, float) - self.lower[self.nx:])
                / (self.upper[self.nx:] - self.lower[self.nx:]))

    def _features(self, zs: np.ndarray) -> np.ndarray:
        # the state part of zs is scaled by the state basis' own box (same lo, hi)
        psi, psi_u = self._state_features(zs[:, :self.nx])
        if self.control_map is not None:  # back to raw u, then the map
            lo, hi = self.lower[self.nx:], self.upper[self.nx:]
            u = lo + 0.5 * (zs[:, self.nx:] + 1.0) * (hi - lo)
            return self._product(psi, self._unit_controls(u), psi_u)
        return self._product(psi, 0.5 * (zs[:, self.nx:] + 1.0), psi_u)

    def u_quadratic_form(self, x: ArrayLike) -> QuadraticInU:
        """The quadratic form in raw ``u`` of every feature at states ``x`` (P, nx).

        Returned in factored form (``psi(x)`` and the monomials' coefficients), so
        ``coefficients(theta)`` costs one (P, S) x (S, C) product instead of
        contracting the full (P, size, nu, nu) tensor.
        """
        x = _check_rows("x", x, self.nx)
        psi, psi_u = self._state_features(self.state_basis.scaled(x))  # (P, S)
        return _ProductForm(self, psi, *self._control_form, psi_u=psi_u)


class _ProductForm(QuadraticInU):
    """:class:`QuadraticInU` of ``psi(x) (x) m(u)``, kept factored (see ``u_quadratic_form``)."""

    def __init__(self, basis: QuadraticInControls, psi, Hu, gu, cu, psi_u=None):
        self.basis, self.psi, self.Hu, self.gu, self.cu = basis, psi, Hu, gu, cu
        self.psi_u = psi_u

    @staticmethod
    def _outer(psi: np.ndarray, part: np.ndarray) -> np.ndarray:
        P, S = psi.shape
        flat = part.reshape(len(part), -1)                          # (C, rest)
        return (psi[:, :, None, None] * flat[None, None]).reshape(
            P, S * part.shape[0], *part.shape[1:])

    def _expand(self, part: np.ndarray) -> np.ndarray:
        if self.psi_u is None:
            return self._outer(self.psi, part)
        return np.concatenate([self._outer(self.psi, part[:1]),
                               self._outer(self.psi_u, part[1:])], axis=1)

    # the full tensors, for code that stacks forms (mfal.bases.Stacked)
    H = property(lambda self: self._expand(self.Hu))
    g = property(lambda self: self._expand(self.gu))
    c = property(lambda self: self._expand(self.cu[:, None])[..., 0])

    def _per_monomial(self, theta: np.ndarray, rows=slice(None)) -> np.ndarray:
        """``psi(x) Theta`` per monomial: (P, C, F) for theta (size, F)."""
        psi = self.psi[rows]
        P, S = psi.shape
        C = len(self.cu)
        th = theta.reshape(self.basis.size, -1)
        if self.psi_u is None:
            return (psi @ th.reshape(S, -1)).reshape(P, C, -1)
        rest = (self.psi_u[rows] @ th[S:].reshape(self.psi_u.shape[1], -1)).reshape(P, C - 1, -1)
        return np.concatenate([(psi @ th[:S])[:, None, :], rest], axis=1)

    def coefficients(self, theta) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        T = self._per_monomial(np.asarray(theta, float))[:, :, 0]  # (P, C) per monomial
        nu = self.gu.shape[1]
        return ((T @ self.Hu.reshape(len(self.Hu), -1)).reshape(-1, nu, nu), T @ self.gu,
                T @ self.cu)

    def features(self, u) -> np.ndarray:
        """``phi(x, u)`` (P, size) at these states for controls ``u`` (P, nu)."""
        return self.basis._product(self.psi, self.basis._unit_controls(u), self.psi_u)

    def averaged_features(self, weights, u) -> np.ndarray:
        """``sum_p weights[k, p] phi(x_p, u_k)`` (K, size) for weights (K, P) over these
        states and one control per row (K, nu): ``phi`` is linear in ``psi`` for fixed
        ``u``, so the states are averaged first (mfal.path_values' recursion)."""
        weights = np.asarray(weights, float)
        psi_u = None if self.psi_u is None else weights @ self.psi_u
        return self.basis._product(weights @ self.psi, self.basis._unit_controls(u), psi_u)

    def values(self, u, theta, rows=slice(None)) -> np.ndarray:
        """``phi(x, u)^T theta`` without forming ``phi``: (P,) or (P, F) for theta (size, F).

        ``psi(x) Theta`` per monomial, then contracted with ``m(u)``: (P, S) x (S, C F)
        instead of the (P, S C) feature matrix (LSTDf's 24 backups on the wrist).
        """
        theta = np.asarray(theta, float)
        m = self.basis._monomials(self.basis._unit_controls(u))          # (P, C)
        out = np.einsum("pc,pcf->pf", m, self._per_monomial(theta, rows))
        return out[:, 0] if theta.ndim == 1 else out
