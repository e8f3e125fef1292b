"""Curvature of absolute values for the ILQG cost model (a majorant, as in IRLS).

``|a|`` has zero second derivative away from 0, so an eps-absolute feature
(footnote 2) outside its band gives the quadratic model of ILQG no curvature
at all: the step is then set by the Levenberg-Marquardt term alone.  At the
nominal point ``a0`` the quadratic ``a^2 / (2 |a0|) + |a0| / 2`` has the value
and the gradient of ``|a|`` and lies above it (the majorant of iteratively
reweighted least squares).  :func:`hessian_with_abs_majorant` differentiates a
cost with every ``fabs`` node of its expression graph replaced by that
quadratic, ``|a0|`` held fixed: the gradient is exact, so ILQG's fixed points
are unchanged; only the model's curvature differs.
"""

from __future__ import annotations

import casadi as ca

__all__ = ["hessian_with_abs_majorant"]

_FLOOR = 1e-8  # |a0| below this: curvature capped at 1 / _FLOOR


def _rewrite(expr: ca.SX):
    """``expr`` with each ``fabs(a)`` replaced by ``a^2 / (2 p) + p / 2`` (new symbol ``p``).

    Returns the rewritten scalar expression, the symbols ``p`` and, for each,
    the original ``|a|`` that it stands for.
    """
    memo: dict = {}
    symbols, values = [], []

    def visit(e: ca.SX) -> ca.SX:
        key = e.element_hash()
        if key in memo:
            return memo[key]
        if e.is_symbolic() or e.is_constant() or e.n_dep() == 0:
            out = e
        elif e.is_op(ca.OP_FABS):
            a = visit(e.dep(0))
            p = ca.SX.sym(f"abs{len(symbols)}")
            symbols.append(p)
            values.append(ca.fmax(ca.fabs(e.dep(0)), _FLOOR))
            out = a * a / (2 * p) + p / 2
        elif e.n_dep() == 1:
            out = ca.SX.unary(e.op(), visit(e.dep(0)))
        else:
            out = ca.SX.binary(e.op(), visit(e.dep(0)), visit(e.dep(1)))
        memo[key] = out
        return out

    return visit(expr), symbols, values


def hessian_with_abs_majorant(cost: ca.SX, z: ca.SX) -> ca.SX:
    """Hessian of scalar ``cost`` in ``z``, each ``|a|`` curved as its majorant at ``z``."""
    rewritten, symbols, values = _rewrite(ca.SX(cost))
    H = ca.hessian(rewritten, z)[0]
    if not symbols:
        return H
    return ca.substitute(H, ca.vertcat(*symbols), ca.vertcat(*values))
