"""The greedy step of LSPIf (Algorithm 2, step 5; eq. 10): ``argmin_u phi(x, u)^T theta``.

Closed form for a basis quadratic in ``u`` (an exact box QP per state); otherwise
a vectorised search over precomputed candidate features with local refinement,
optionally kept on the support of the data so that it cannot exploit the basis's
extrapolation.  This is the hot loop of the model-free learner.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from . import compiled_box_qp
from .bases import ValueBasis, _check_rows
from .demonstrations import check_flag, check_real, check_whole

__all__ = ["GreedyStep", "box_qp_argmin", "candidate_grid"]


def candidate_grid(lower: ArrayLike, upper: ArrayLike, points_per_dim: int) -> np.ndarray:
    """Full grid of ``points_per_dim`` values per control dimension: (n^nu, nu)."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
        raise ValueError("control_bounds: a candidate search needs finite control bounds")
    points_per_dim = check_whole("candidates", points_per_dim, 2,
                                 need="points per dimension must be an integer >= 2")
    axes = [np.linspace(a, b, points_per_dim) for a, b in zip(lower, upper)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, lower.size)


def box_qp_argmin(H: np.ndarray, g: np.ndarray, c: np.ndarray, lower: ArrayLike,
                  upper: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``argmin_u u^T H u + g^T u + c`` over a box, per row, for small ``nu``.

    Every face of the box (each coordinate free, at ``lo`` or at ``hi``) is tried:
    the stationary point of the free coordinates is a candidate when their
    Hessian block is positive definite and the point lies in the box.  The
    global minimum of a quadratic over a box lies at such a point even when
    ``H`` is indefinite.  Raises ``ValueError`` when unbounded below.
    """
    P, nu = g.shape
    lower, upper = _check_box(lower, upper, nu)
    if nu == 2 and np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)):
        return _box_qp_2d(H, g, c, lower, upper)
    H = 0.5 * (H + np.swapaxes(H, 1, 2))  # u^T H u reads only the symmetric part
    best_u, best_q = np.full((P, nu), np.nan), np.full(P, np.inf)
    scale = np.maximum(np.abs(H).reshape(P, -1).max(axis=1), 1e-300)
    for faces in np.ndindex(*(3,) * nu):  # 0 free, 1 at lower, 2 at upper
        faces = np.array(faces)
        fixed_val = np.where(faces == 1, lower, upper)
        fixed = faces != 0
        if np.any(~np.isfinite(fixed_val[fixed])):
            continue
        u = np.broadcast_to(np.where(fixed, fixed_val, 0.0), (P, nu)).copy()
        ok = np.ones(P, bool)
        free = np.flatnonzero(~fixed)
        if free.size:
            Hff = H[:, free][:, :, free]
            rhs = -(g[:, free] + 2.0 * np.einsum("pij,pj->pi", H[:, free][:, :, fixed],
                                                 u[:, fixed]))
            ok, sol = _stationary_point(Hff, rhs, scale)
            if not ok.all():  # a flat direction: bounded below only if the slope is 0 there
                rest = ~ok
                ok_s, sol_s = _singular_stationary_point(Hff[rest], rhs[rest], scale[rest])
                ok[rest], sol[rest] = ok_s, sol_s
            ok &= _inside(sol, lower[free], upper[free])
            u[:, free] = np.clip(sol, lower[free], upper[free])
        q = np.einsum("pi,pij,pj->p", u, H, u) + np.einsum("pi,pi->p", g, u) + c
        better = ok & (q < best_q)
        best_u[better], best_q[better] = u[better], q[better]
    if not np.all(np.isfinite(best_q)):
        raise ValueError("greedy step: phi(x, u)^T theta is unbounded below in u (Hessian in u "
                         "not positive definite and unbounded controls); bound the controls")
    return best_u, best_q


def _box_qp_2d(H, g, c, lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """:func:`box_qp_argmin` for two bounded controls, all 9 faces at once.

    Candidates: the 4 corners, the stationary point on each of the 4 edges and
    the interior one, each clipped to the box.  Every candidate is then a feasible
    point, and the set contains the minimiser (a stationary point of some face),
    so the smallest value among them is the minimum: no admissibility masks are
    needed.  A stationary point that does not exist (zero or subnormal curvature)
    may come out NaN and is never selected.  About 2x faster than masking each face;
    the candidates fill two (9, P) arrays, clipped once each (the greedy step calls
    this 25 times per oracle call, on a few hundred states: numpy's per-call
    overhead, not arithmetic, sets its time).  Rows with non-finite coefficients
    return NaN.
    """
    # overflow and 0 * inf are expected at extreme scales; such candidates are dropped below
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        a, d = H[:, 0, 0], H[:, 1, 1]
        b = 0.5 * (H[:, 0, 1] + H[:, 1, 0])
        g0, g1 = g[:, 0], g[:, 1]
        (l0, l1), (h0, h1) = lower, upper
        P = len(g)
        U0, U1 = np.empty((9, P)), np.empty((9, P))
        U0[0:2], U0[2:4], U1[0:4:2], U1[1:4:2] = l0, h0, l1, h1          # the corners
        half_a = 0.5 / np.where(a != 0.0, a, 1.0)  # 1 / den, finite where den vanishes
        half_d = 0.5 / np.where(d != 0.0, d, 1.0)  # (the point is clipped anyway)
        two_b = 2.0 * b
        U0[4], U0[5] = -(g0 + two_b * l1) * half_a, -(g0 + two_b * h1) * half_a  # u1 at a bound
        U1[4], U1[5] = l1, h1
        U0[6], U0[7] = l0, h0                                             # u0 at a bound
        U1[6], U1[7] = -(g1 + two_b * l0) * half_d, -(g1 + two_b * h0) * half_d
        det = a * d - b * b
        r = 0.5 / np.where(det != 0.0, det, 1.0)                          # (2H) u = -g
        U0[8], U1[8] = (b * g1 - d * g0) * r, (b * g0 - a * g1) * r
        np.clip(U0, l0, h0, out=U0)
        np.clip(U1, l1, h1, out=U1)
        # Q = U0 (a U0 + 2b U1 + g0) + U1 (d U1 + g1) + c, in place (a third faster)
        Q = a * U0
        Q += two_b * U1
        Q += g0
        Q *= U0
        Q1 = d * U1
        Q1 += g1
        Q1 *= U1
        Q += Q1
        Q += c
        # a stationary point whose 1 / den overflowed (subnormal or inf - inf) is NaN: it must
        # not win the argmin; the corners stay finite for finite inputs
        Q[np.isnan(Q)] = np.inf
    flat = np.argmin(Q, axis=0) * P + np.arange(P)  # the best candidate's flat index
    u, q = np.stack([np.take(U0, flat), np.take(U1, flat)], axis=1), np.take(Q, flat)
    # a row with a non-finite coefficient has no minimum to report (each one tested: a sum
    # of them would also flag huge finite ones whose sum overflows)
    bad = ~(np.isfinite(H.reshape(P, 4)).all(axis=1) & np.isfinite(g).all(axis=1)
            & np.isfinite(c))
    if bad.any():
        u[bad], q[bad] = np.nan, np.nan
    return u, q


def _finite_argmin(H, g, c, actions, inadmissible=None) -> tuple[np.ndarray, np.ndarray]:
    """``argmin_u u^T H u + g^T u + c`` over a finite action set (C, nu), per row; actions
    marked ``inf`` in ``inadmissible`` (P, C) are not chosen."""
    Q = (np.einsum("ci,pij,cj->pc", actions, H, actions, optimize=True) + g @ actions.T
         + c[:, None])
    if inadmissible is not None:
        Q = Q + inadmissible
    best = np.argmin(np.where(np.isnan(Q), np.inf, Q), axis=1)
    u, q = actions[best].copy(), Q[np.arange(len(best)), best]
    bad = ~(np.isfinite(H).reshape(len(g), -1).all(axis=1) & np.isfinite(g).all(axis=1)
            & np.isfinite(c))
    u[bad], q[bad] = np.nan, np.nan  # as the box QP: no minimum to report
    return u, q


def _inside(sol, lower, upper) -> np.ndarray:
    """Rows of ``sol`` inside the box up to rounding."""
    tol = 1e-12 * (1.0 + np.abs(sol))
    return np.all((sol >= lower - tol) & (sol <= upper + tol), axis=1)


def _stationary_point(Hff, rhs, scale) -> tuple[np.ndarray, np.ndarray]:
    """Solve ``2 Hff u = rhs`` per row where ``Hff`` is positive definite: (ok, u).

    One and two free coordinates (every face for ``nu <= 2``) in closed form: a
    batched LAPACK call costs more than the arithmetic for thousands of 2 x 2 systems.
    """
    P, n = rhs.shape
    if n == 1:
        h = Hff[:, 0, 0]
        ok = h > 1e-12 * scale
        return ok, np.where(ok, rhs[:, 0] / np.where(ok, 2.0 * h, 1.0), 0.0)[:, None]
    if n == 2:
        a, b, d = Hff[:, 0, 0], 0.5 * (Hff[:, 0, 1] + Hff[:, 1, 0]), Hff[:, 1, 1]
        det = a * d - b * b
        ok = (a > 1e-12 * scale) & (det > 1e-24 * scale**2)
        inv = np.where(ok, 0.5 / np.where(ok, det, 1.0), 0.0)
        return ok, np.stack([(d * rhs[:, 0] - b * rhs[:, 1]) * inv,
                             (a * rhs[:, 1] - b * rhs[:, 0]) * inv], axis=1)
    ok = np.linalg.eigvalsh(Hff)[:, 0] > 1e-12 * scale
    sol = np.zeros((P, n))
    if ok.any():
        sol[ok] = np.linalg.solve(2.0 * Hff[ok], rhs[ok][..., None])[..., 0]
    return ok, sol


def _singular_stationary_point(Hff, rhs, scale) -> tuple[np.ndarray, np.ndarray]:
    """Where ``Hff`` is positive semi-definite and singular: the least-norm solution of
    ``2 Hff u = rhs`` when it is consistent (the quadratic is then bounded below on the
    face, flat along the null space), else ``ok = False``."""
    w, V = np.linalg.eigh(0.5 * (Hff + np.swapaxes(Hff, 1, 2)))
    tiny = 1e-12 * scale[:, None]
    psd = w[:, 0] > -tiny[:, 0]
    inv = np.where(w > tiny, 0.5 / np.where(w > tiny, w, 1.0), 0.0)
    coef = np.einsum("pji,pj->pi", V, rhs)
    sol = np.einsum("pij,pj->pi", V, inv * coef)
    # consistent: rhs has no part along the null space, up to rounding
    null_part = np.where(w > tiny, 0.0, coef)
    size = np.abs(rhs).max(axis=1) + scale * np.abs(sol).max(axis=1) + 1e-300
    ok = psd & (np.abs(null_part).max(axis=1) <= 1e-9 * size)
    return ok, sol


def _check_box(lower, upper, nu: int) -> tuple[np.ndarray, np.ndarray]:
    """The control box as two (nu,) arrays; NaN or ``lo > hi`` is a ValueError."""
    lower = np.broadcast_to(np.asarray(lower, float), (nu,))
    upper = np.broadcast_to(np.asarray(upper, float), (nu,))
    if np.isnan(lower).any() or np.isnan(upper).any() or np.any(lower > upper):
        raise ValueError(f"control_bounds: need lo <= hi without NaN, got {lower.tolist()}, "
                         f"{upper.tolist()}")
    return lower, upper


class GreedyStep:
    """``argmin_u phi(x, u)^T theta`` over the control box at a fixed set of states.

    What depends only on the states is computed here once: the quadratic form in
    ``u`` for a basis quadratic in ``u``, else the features of every candidate.

    Parameters
    ----------
    basis : ValueBasis
    states : array (P, nx)
    lower, upper : arrays (nu,)
        Control box (may be infinite only with the closed form).
    candidates : int or array (C, nu)
        Grid points per control dimension, or an explicit candidate set.  With the
        closed form an explicit set replaces the box: the exact minimum over those
        actions (e.g. recorded ones, so that the policy stays on the data's support).
    refine : int
        Rounds of local pattern search around the best candidate (step halves each round).
    closed_form : bool, optional
        Default: whenever ``basis.quadratic_in_u``.
    support : array (S, nx + nu), optional
        Sample points ``(x_i, u_i)``.  With ``support_radius``, a candidate is
        admissible only within that scaled distance of a sample, so the argmin
        cannot exploit the basis's extrapolation; a state with no admissible
        candidate takes the one nearest the data.
    support_radius : float, optional
        In the basis's scaled units (the box maps to ``[-1, 1]``).  It needs candidates to
        hold near the data: a candidate search, or the closed form over an explicit action
        set; with the closed form over the box it is a ``ValueError``.
    """

    def __init__(self, basis: ValueBasis, states: ArrayLike, lower: ArrayLike,
                 upper: ArrayLike, *, candidates: int | ArrayLike = 11,
                 refine: int = 2, closed_form: bool | None = None,
                 support: ArrayLike | None = None, support_radius: float | None = None):
        self.basis, self.states = basis, np.asarray(states, float)
        self.lower, self.upper = _check_box(lower, upper, np.atleast_1d(lower).size)
        self.nu = self.lower.size
        if closed_form is None:
            self.closed_form = bool(basis.quadratic_in_u)
        else:
            self.closed_form = check_flag("closed_form", closed_form)
            if self.closed_form and not hasattr(basis, "u_quadratic_form"):
                raise ValueError(f"closed_form: {type(basis).__name__} has no quadratic form "
                                 f"in u; use the candidate search (closed_form=False)")
        if np.ndim(candidates) == 0:
            candidates = check_whole("candidates", candidates, 2,
                                     need="must be an integer >= 2 (grid points per control) "
                                          "or an array (C, nu) of actions")
        else:
            candidates = _check_rows("candidates", candidates, self.nu)
            if len(candidates) == 0:
                raise ValueError("candidates: the action set is empty")
            if np.any(candidates < self.lower) or np.any(candidates > self.upper):
                raise ValueError("candidates: every candidate action must lie in the "
                                 "control box")
        refine = check_whole("refine", refine, 0, need="must be a non-negative integer")
        if support_radius is not None:
            support_radius = check_real("support_radius", support_radius, positive=True)
            if self.closed_form and np.ndim(candidates) == 0:
                raise ValueError("support_radius: needs candidates to hold near the data; the "
                                 "greedy step of this basis is a box QP (pass candidates=... "
                                 "recorded actions, or closed_form=False)")
        self.actions = None
        self.inadmissible, self.support_tree, self.support_radius = None, None, support_radius
        if self.closed_form:
            self.form = basis.u_quadratic_form(self.states)
            if np.ndim(candidates) != 0:  # a finite action set instead of the box
                self.actions = candidates
                if support_radius is not None:
                    self._hold_near(support, candidates)
                return
            # the box is checked: two bounded controls skip box_qp_argmin's checks per call,
            # and take the compiled kernel when gcc is there (the same results, 4x faster)
            self._box_qp = box_qp_argmin
            if self.nu == 2 and np.all(np.isfinite(self.lower)) \
                    and np.all(np.isfinite(self.upper)):
                self._box_qp = compiled_box_qp.box_qp_2d if compiled_box_qp.compiled() \
                    else _box_qp_2d
            return
        if not (np.all(np.isfinite(self.lower)) and np.all(np.isfinite(self.upper))):
            # the refinement steps are fractions of the box (inf for an infinite one)
            raise ValueError("control_bounds: a candidate search needs finite control bounds")
        if np.ndim(candidates) == 0:
            self.candidates = candidate_grid(self.lower, self.upper, candidates)
            self.step = (self.upper - self.lower) / (candidates - 1)
        else:
            self.candidates = candidates
            self.step = (self.upper - self.lower) / max(
                round(len(self.candidates) ** (1 / self.nu)) - 1, 1)
        self.refine = refine
        P, C = len(self.states), len(self.candidates)
        xs = np.repeat(self.states, C, axis=0)
        us = np.tile(self.candidates, (P, 1))
        self.candidate_features = basis(xs, us).reshape(P, C, basis.size)
        if support_radius is not None:
            self._hold_near(support, self.candidates)
        offsets = np.array(list(np.ndindex(*(3,) * self.nu))) - 1
        self.offsets = offsets[np.any(offsets != 0, axis=1)]

    def _hold_near(self, support, candidates: np.ndarray) -> None:
        """``inadmissible`` (P, C): ``inf`` where ``(x_p, u_c)`` is farther than
        ``support_radius`` from every sample, except each state's nearest candidate."""
        if support is None:
            raise ValueError("support: sample points are needed with support_radius")
        basis, P, C = self.basis, len(self.states), len(candidates)
        tree = self.support_tree = cKDTree(basis.scaled(_check_rows("support", support,
                                                                     basis.n_inputs)))
        z = np.hstack([np.repeat(self.states, C, axis=0), np.tile(candidates, (P, 1))])
        dist = tree.query(basis.scaled(z))[0].reshape(P, C)
        far = dist > self.support_radius
        far[np.arange(P), np.argmin(dist, axis=1)] = False  # never leave a state without one
        self.inadmissible = np.where(far, np.inf, 0.0)

    def __call__(self, theta: ArrayLike, features: bool = True
                 ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """Greedy actions (P, nu), their features (P, size) and values (P,).

        With ``features=False`` the closed form returns ``None`` for the features
        (use :meth:`values` for products with other ``theta``); the candidate search
        has them anyway.
        """
        theta = np.asarray(theta, float)
        if features is not True and features is not False:
            features = check_flag("features", features)
        if self.closed_form:
            if self.actions is None:
                u, q = self._box_qp(*self.form.coefficients(theta), self.lower, self.upper)
            else:
                u, q = _finite_argmin(*self.form.coefficients(theta), self.actions,
                                      self.inadmissible)
            if not features:
                return u, None, q
            phi = getattr(self.form, "features", None)  # a form may know phi(x, u)
            return u, (phi(u) if phi else self.basis(self.states, u)), q
        Q = self.candidate_features @ theta                       # (P, C)
        if self.inadmissible is not None:
            Q = Q + self.inadmissible
        best = np.argmin(Q, axis=1)
        rows = np.arange(len(best))
        u, q = self.candidates[best], Q[rows, best]
        phi = self.candidate_features[rows, best]
        h = self.step / 2.0
        P, T = len(u), len(self.offsets)
        xs = np.repeat(self.states, T, axis=0) if self.refine else None
        for _ in range(self.refine):
            trial = np.clip(u[:, None, :] + self.offsets[None] * h, self.lower, self.upper)
            tphi = self.basis(xs, trial.reshape(-1, self.nu)).reshape(P, T, -1)
            tq = tphi @ theta
            if self.support_tree is not None:  # refined actions stay on the data's support too
                dist = self.support_tree.query(
                    self.basis.scaled(np.hstack([xs, trial.reshape(-1, self.nu)])))[0]
                tq = np.where(dist.reshape(P, T) > self.support_radius, np.inf, tq)
            j = np.argmin(tq, axis=1)
            better = tq[rows, j] < q
            u[better], q[better] = trial[rows, j][better], tq[rows, j][better]
            phi[better] = tphi[rows, j][better]
            h = h / 2.0
        return u, phi, q

    def values(self, u: ArrayLike, theta: ArrayLike,
               rows: slice | ArrayLike = slice(None)) -> np.ndarray:
        """``phi(x, u)^T theta`` at these states (or the ``rows`` of them) for actions ``u``
        (one per state): (P,) or (P, F) for theta (size, F)."""
        if self.closed_form:
            return self.form.values(u, theta, rows)
        return self.basis(self.states[rows], u) @ np.asarray(theta, float)
