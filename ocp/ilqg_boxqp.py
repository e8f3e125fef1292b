"""Symbolic per-node box-QP of ILQG's backward pass (Tassa, Mansard & Todorov 2014).

``min_d 0.5 d^T H d + g^T d`` subject to ``lower <= d <= upper``, written in CasADi
SX so that it unrolls into the compiled backward pass: exact for up to 4 bounded
controls (two controls bounded on both sides, the wrist's and MACCEPA's case, by 5
clipped candidates: 1.06-1.25x faster ILQG solves than the enumeration of active
sets, which the other cases keep, same iterates to 4e-16 in cost), projected Newton
(their Algorithm 1) beyond.  Also what it is built on, which the passes use too: an
unrolled Cholesky factorisation and solve, and clamping of the bounded controls.
"""

from __future__ import annotations

import itertools

import casadi as ca
import numpy as np

__all__ = ["box_qp", "cholesky", "cholesky_solve", "clamp"]

_PD_MIN = 1e-12  # smallest Cholesky pivot accepted as positive definite


def cholesky(A: ca.SX, n: int):
    """Lower Cholesky factor of ``A`` (n x n, SX) and a flag: 1 if positive definite."""
    L = [[ca.SX(0) for _ in range(n)] for _ in range(n)]
    ok = ca.SX(1)
    for j in range(n):
        s = A[j, j] - sum((L[j][p] ** 2 for p in range(j)), ca.SX(0))
        ok = ok * (s > _PD_MIN)
        L[j][j] = ca.sqrt(ca.if_else(s > _PD_MIN, s, 1.0))  # safe value when it fails
        for i in range(j + 1, n):
            r = A[i, j] - sum((L[i][p] * L[j][p] for p in range(j)), ca.SX(0))
            L[i][j] = r / L[j][j]
    return L, ok


def cholesky_solve(L, B: ca.SX, n: int) -> ca.SX:
    """Solve ``L L^T X = B`` by forward and back substitution (unrolled)."""
    y = [None] * n
    for i in range(n):
        y[i] = (B[i, :] - sum((L[i][p] * y[p] for p in range(i)), ca.SX.zeros(1, B.shape[1])))
        y[i] = y[i] / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum((L[p][i] * x[p] for p in range(i + 1, n)),
                           ca.SX.zeros(1, B.shape[1]))) / L[i][i]
    return ca.vertcat(*x)


def clamp(v, lower, upper, bounded):
    """Clamp entries of ``v`` whose control is bounded; leave the others untouched."""
    return ca.vertcat(*[ca.fmin(ca.fmax(v[i], lower[i]), upper[i]) if bounded[i] else v[i]
                        for i in range(v.numel())])


def _masked_solve(H, rhs, free, nu):
    """Solve on the free set: ``(D H D + I - D) X = D rhs`` with ``D = diag(free)``."""
    D = ca.diag(free)
    L, _ = cholesky(ca.mtimes([D, H, D]) + ca.diag(1 - free), nu)
    return cholesky_solve(L, ca.mtimes(D, rhs), nu)


def _box_qp_enumerate(H, g, lower, upper, sides):
    """Exact box-QP for few bounded controls: try every active set, keep the best feasible.

    Each bounded control is free, at its lower or at its upper bound (3^n_b sets);
    the minimiser of the strictly convex QP is the best feasible stationary point
    of these.  Returns the minimiser and the free mask at it.
    """
    nu = g.numel()
    choices = [(0,) + ((1,) if lo else ()) + ((2,) if hi else ()) for lo, hi in sides]
    best = best_v = best_free = None
    for combo in itertools.product(*choices):
        free = ca.DM([1.0 if c == 0 else 0.0 for c in combo])
        fixed = ca.vertcat(*[0 if c == 0 else (lower[i] if c == 1 else upper[i])
                             for i, c in enumerate(combo)])
        d = fixed - _masked_solve(H, g + ca.mtimes(H, fixed), free, nu)
        feasible = ca.SX(1)
        for i, c in enumerate(combo):
            if c == 0 and any(sides[i]):
                feasible = feasible * (d[i] >= lower[i]) * (d[i] <= upper[i])
                d[i] = ca.fmin(ca.fmax(d[i], lower[i]), upper[i])  # rounding at the bound
        v = ca.dot(g, d) + 0.5 * ca.bilin(H, d, d)
        if best is None:
            best, best_v, best_free = d, ca.if_else(feasible, v, np.inf), ca.SX(free)
            continue
        better = ca.logic_and(feasible, v < best_v)
        best = ca.if_else(better, d, best)
        best_free = ca.if_else(better, free, best_free)
        best_v = ca.if_else(better, v, best_v)
    return best, best_free


def _box_qp_2d(H, g, lower, upper):
    """Exact box-QP for two controls bounded on both sides, from 5 clipped candidates.

    The interior stationary point and the stationary point on each of the 4 edges,
    each clipped to the box, are feasible.  For a strictly convex QP the clipped
    point of an edge is that edge's minimiser (corners included), and the minimiser
    is the interior point or lies on an edge, so the least value wins.  About 170
    SX instructions against about 400 for enumerating masked solves.  A control is
    clamped where the winner is at its bound with the gradient pushing outwards.
    Denominators are guarded as :func:`cholesky` tests its pivots, so an ``H`` that
    is not positive definite gives finite (unused) values; the caller reports it.
    """
    a, b, c = H[0, 0], 0.5 * (H[0, 1] + H[1, 0]), H[1, 1]
    g0, g1 = g[0], g[1]
    (l0, l1), (h0, h1) = (lower[0], lower[1]), (upper[0], upper[1])

    def safe(den):
        return ca.if_else(den > _PD_MIN, den, 1.0)

    def clip(v, lo, hi):
        return ca.fmin(ca.fmax(v, lo), hi)

    ia, ic = 1.0 / safe(a), 1.0 / safe(c)
    # a c - b^2 as the product of the Cholesky pivots a and c - b^2 / a, each guarded as
    # cholesky() tests them: a guard on a c - b^2 itself would replace a small but
    # positive-definite determinant (H = 1e-6 I) by 1 and misplace the interior point
    det = safe(a) * safe(c - b * b * ia)
    candidates = [(clip((b * g1 - c * g0) / det, l0, h0), clip((b * g0 - a * g1) / det, l1, h1))]
    for s in (l1, h1):  # d1 at a bound, d0 on its edge
        candidates.append((clip(-(g0 + b * s) * ia, l0, h0), s))
    for s in (l0, h0):  # d0 at a bound, d1 on its edge
        candidates.append((s, clip(-(g1 + b * s) * ic, l1, h1)))
    best0 = best1 = best_v = None
    for d0, d1 in candidates:
        v = d0 * (g0 + 0.5 * a * d0 + b * d1) + d1 * (g1 + 0.5 * c * d1)
        if best_v is None:
            best0, best1, best_v = d0, d1, v
            continue
        better = v < best_v
        best0, best1 = ca.if_else(better, d0, best0), ca.if_else(better, d1, best1)
        best_v = ca.if_else(better, v, best_v)
    # clamped: at a bound with the gradient pushing outwards (Tassa et al.'s rule, as the
    # projected-Newton path); a control on its bound with zero gradient stays free
    grad0 = g0 + a * best0 + b * best1
    grad1 = g1 + b * best0 + c * best1
    clamped = [ca.logic_or(ca.logic_and(d <= lo, gr > 0), ca.logic_and(d >= hi, gr < 0))
               for d, gr, lo, hi in ((best0, grad0, l0, h0), (best1, grad1, l1, h1))]
    return ca.vertcat(best0, best1), 1 - ca.vertcat(*clamped)


def _box_qp_projected_newton(H, g, lower, upper, start, bounded, iterations, ls_steps):
    """Projected-Newton box-QP (Tassa et al. 2014, Alg. 1), unrolled, for many controls."""
    nu = g.numel()

    def clamped_mask(d):
        grad = g + ca.mtimes(H, d)
        return ca.vertcat(*[ca.logic_or(ca.logic_and(d[i] <= lower[i], grad[i] > 0),
                                        ca.logic_and(d[i] >= upper[i], grad[i] < 0))
                            if bounded[i] else ca.SX(0) for i in range(nu)]), grad

    def value(d):
        return ca.dot(g, d) + 0.5 * ca.bilin(H, d, d)

    d = clamp(start, lower, upper, bounded)
    for _ in range(iterations):
        clamped, grad = clamped_mask(d)
        search = -_masked_solve(H, grad, 1 - clamped, nu)  # Newton step on the free set
        sdotg, v0, new = ca.dot(search, grad), value(d), d
        for j in reversed(range(ls_steps)):  # first accepted step wins: build from the end
            cand = clamp(d + 0.5 ** j * search, lower, upper, bounded)
            armijo = (value(cand) - v0) <= 0.1 * ca.dot(grad, cand - d)
            new = ca.if_else(ca.logic_and(armijo, sdotg < 0), cand, new)
        d = new
    clamped, _ = clamped_mask(d)
    return d, 1 - clamped


def box_qp(H, g, Qux, lower, upper, start, sides, iterations, ls_steps):
    """Box-QP ``min 0.5 d'Hd + g'd, lower <= d <= upper`` of one node (Tassa et al. 2014).

    Two controls bounded on both sides: 5 clipped candidates
    (:func:`_box_qp_2d`); otherwise an exact enumeration of active sets for up to 4
    bounded controls, projected Newton beyond.  Returns the minimiser ``k``, the
    gains ``K`` (rows of clamped controls zero) and the positive-definiteness flag
    of ``H``.
    """
    nu = g.numel()
    _, ok = cholesky(H, nu)
    bounded = [lo or hi for lo, hi in sides]
    if nu == 2 and all(lo and hi for lo, hi in sides):
        d, free = _box_qp_2d(H, g, lower, upper)
    elif sum(bounded) <= 4:
        d, free = _box_qp_enumerate(H, g, lower, upper, sides)
    else:
        d, free = _box_qp_projected_newton(H, g, lower, upper, start, bounded, iterations,
                                           ls_steps)
    return d, -_masked_solve(H, Qux, free, nu), ok
