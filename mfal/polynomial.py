"""Polynomial value basis over ``z = (x, u)`` (the paper's LQR basis, Section III-C).

Monomials of the inputs rescaled to ``[-1, 1]``.  A basis at most quadratic in
``u`` exposes its quadratic form, so the greedy step is an exact box QP.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from .bases import QuadraticInU, ValueBasis, _check_rows, control_quadratics
from .demonstrations import check_whole

__all__ = ["Polynomial"]


class Polynomial(ValueBasis):
    """Monomials of the scaled inputs ``z = (x, u)`` in ``[-1, 1]``.

    Parameters
    ----------
    nx, nu : int
        State and control dimensions (``z`` has ``nx + nu`` entries, state first).
    monomials : sequence of exponent tuples, optional
        One tuple of ``nx + nu`` non-negative integers per feature.
    degree : int, optional
        Instead of ``monomials``: every monomial of total degree ``0..degree``
        (constant included), with at most ``max_u_degree`` in the controls.
    max_u_degree : int, optional
        With ``degree``; ``2`` keeps the basis quadratic in ``u`` (closed-form greedy step).
    scale : (lo, hi)
        Per-dimension box mapped to ``[-1, 1]``.  A box symmetric about 0 keeps
        monomials proportional to the raw ones (needed for the paper's exact LQR basis).
    """

    # No ridge: with as many samples in general position as monomials the fit is
    # exact (the paper's LQR case), and any ridge would bias it.
    default_ridge = 0.0

    def __init__(self, nx: int, nu: int, *, monomials: Sequence[Sequence[int]] | None = None,
                 degree: int | None = None, max_u_degree: int | None = None,
                 scale: tuple[ArrayLike, ArrayLike] | None = None):
        if not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool)
                   for v in (nx, nu)) or nx < 1 or nu < 0:
            # nu = 0: a state basis, e.g. inside QuadraticInControls
            raise ValueError(f"nx, nu: need integers nx >= 1 and nu >= 0, got {nx!r}, {nu!r}")
        nx, nu = int(nx), int(nu)
        if max_u_degree is not None:
            max_u_degree = check_whole("max_u_degree", max_u_degree, 0,
                                       need="must be a non-negative integer")
        if (monomials is None) == (degree is None):
            raise ValueError("Polynomial: give exactly one of monomials or degree")
        if monomials is None:
            degree = check_whole("degree", degree, 1, need="must be a positive integer")
            cap = degree if max_u_degree is None else max_u_degree
            monomials = [e for d in range(degree + 1)
                         for e in _exponents(nx + nu, d) if sum(e[nx:]) <= cap]
        try:
            exps = np.asarray(monomials)
        except (TypeError, ValueError):  # ragged tuples
            exps = np.empty(0)
        if exps.ndim != 2 or exps.shape[1] != nx + nu or exps.shape[0] == 0:
            raise ValueError(f"monomials: expected tuples of {nx + nu} exponents, got shape "
                             f"{exps.shape}")
        if not np.issubdtype(exps.dtype, np.integer) or np.any(exps < 0):
            raise ValueError("monomials: exponents must be non-negative integers")
        if len({tuple(e) for e in exps}) != len(exps):
            raise ValueError("monomials: duplicate monomials make A singular")
        super().__init__(nx + nu, scale if scale is not None else (-np.ones(nx + nu),
                                                                 np.ones(nx + nu)))
        self.nx, self.nu = nx, nu
        self.exponents = exps.astype(int)
        self.size = len(exps)
        self.quadratic_in_u = bool(np.all(self.exponents[:, nx:].sum(axis=1) <= 2))

    @classmethod
    def paper_lqr(cls, scale: tuple[ArrayLike, ArrayLike] | None = None) -> Polynomial:
        """The paper's ``(q^2, qdot^2, u^2, q qdot, q u, qdot u)`` for ``x = (q, qdot)``,
        scalar ``u``."""
        return cls(2, 1, monomials=[(2, 0, 0), (0, 2, 0), (0, 0, 2), (1, 1, 0), (1, 0, 1),
                                    (0, 1, 1)], scale=scale)

    def __repr__(self) -> str:
        return f"Polynomial(size={self.size}, nx={self.nx}, nu={self.nu})"

    def _features(self, zs: np.ndarray) -> np.ndarray:
        return np.prod(zs[:, None, :] ** self.exponents[None], axis=2)

    def u_quadratic_form(self, x: ArrayLike) -> QuadraticInU:
        """Per-state coefficients of every feature as a quadratic in raw ``u``.

        With ``s = a * u + b`` the scaled controls, a monomial's control part is
        1, ``s_i``, ``s_i^2`` or ``s_i s_j``; expanding in ``u`` gives ``H, g, c``.
        """
        if not self.quadratic_in_u:
            raise ValueError("u_quadratic_form: basis has monomials of degree > 2 in u")
        nx, nu = self.nx, self.nu
        x = _check_rows("x", x, nx)
        xs = 2.0 * (x - self.lower[:nx]) / (self.upper[:nx] - self.lower[:nx]) - 1.0
        xpart = np.prod(xs[:, None, :] ** self.exponents[None, :, :nx], axis=2)  # (P, F)
        a = 2.0 / (self.upper[nx:] - self.lower[nx:])
        b = -1.0 - a * self.lower[nx:]
        monomials = [tuple(i for i in range(nu) for _ in range(e[i]))
                     for e in self.exponents[:, nx:]]          # control part in scaled s
        Hu, gu, cu = control_quadratics(monomials, a, b)
        return QuadraticInU(xpart[:, :, None, None] * Hu[None], xpart[:, :, None] * gu[None],
                            xpart * cu[None])


def _exponents(n: int, d: int):
    for combo in itertools.combinations_with_replacement(range(n), d):
        e = [0] * n
        for i in combo:
            e[i] += 1
        yield tuple(e)
