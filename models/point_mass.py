"""The 1-D point mass of the paper's LQR case, eq. (12): ``xdot = A x + b u``."""

from __future__ import annotations

import casadi as ca
import numpy as np

from .plant import Plant

__all__ = ["point_mass"]


def point_mass(mass: float = 0.02, input_scale: float = 1.0) -> Plant:
    """Point mass ``x = (q, qdot)``, ``qdot' = input_scale * u / mass``, force ``u`` unbounded.

    Parameters
    ----------
    mass : float
        Mass [kg].  The paper leaves it unstated.  With 1 kg two 50 Hz steps
        barely move the state, so the features of (13) hardly change with ``w``
        (d v / d w1 = (-0.003, 0.012) at w* = (0.8, 0.2)); the default 0.02 kg
        (the LQR study's, :mod:`studies.lqr`) gives v* = (3.70, 0.59) and
        d v / d w1 = (-1.78, 7.11): identifiable.
    input_scale : float
        Multiplies ``b``; the paper's "incorrect model" uses 0.8.
    """
    if not (np.isfinite(mass) and mass > 0):
        raise ValueError(f"mass: must be positive and finite, got {mass}")
    if not np.isfinite(input_scale):
        raise ValueError(f"input_scale: must be finite, got {input_scale}")
    q, qdot, u = ca.SX.sym("q"), ca.SX.sym("qdot"), ca.SX.sym("u")
    rhs = ca.vertcat(qdot, input_scale * u / mass)
    return Plant("point_mass", ca.vertcat(q, qdot), u, rhs, (-np.inf, np.inf),
                 control_units=("N",))
