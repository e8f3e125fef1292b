"""MACCEPA variable-stiffness joint (Van Ham et al. 2007) with servo dynamics.

``a = m1 - q``, ``gamma = sqrt(B^2 + C^2 - 2 B C cos a)``,
``beta = r_d m2 - (C - B)``, ``tau = kappa B C sin(a) (1 + beta / gamma)``,
``I qddot = tau - d qdot``; each servo ``m_i'' = alpha^2 (u_i - m_i) - 2 alpha m_i'``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import casadi as ca
import numpy as np

from .plant import Plant, check_parameters

__all__ = ["MaccepaParameters", "maccepa"]


@dataclass(frozen=True)
class MaccepaParameters:
    """Hardware values from the Edinburgh group's public 1-DOF code (notes.md)."""

    kappa: float = 323.0           # N/m, spring constant
    B: float = 0.03                # m, lever arm on the joint
    C: float = 0.18                # m, pin distance on the link
    r_d: float = 0.01              # m, pretension drum radius
    inertia: float = 6.13e-3       # kg m^2, link inertia
    damping: float = 2.4e-3        # N m s/rad, joint viscous damping
    servo_bandwidth: float = 25.0  # 1/s, alpha of the critically damped servos
    u1_max: float = np.pi / 2      # rad, equilibrium servo range +-u1_max
    u2_max: float = np.pi          # rad, pretension servo range [0, u2_max]


def maccepa(**params) -> Plant:
    """MACCEPA plant, state ``(q, qdot, m1, m1dot, m2, m2dot)``, commands ``(u1, u2)``."""
    names = {f.name for f in fields(MaccepaParameters)}
    unknown = sorted(set(params) - names)
    if unknown:
        raise ValueError(f"maccepa: unknown parameter(s) {', '.join(unknown)}")
    p = MaccepaParameters(**params)
    check_parameters("maccepa", asdict(p), non_negative=("damping",),
                     positive=("inertia", "kappa", "B", "C", "r_d", "servo_bandwidth",
                               "u1_max", "u2_max"))
    q, qdot, m1, m1dot, m2, m2dot = (ca.SX.sym(n) for n in
                                     ("q", "qdot", "m1", "m1dot", "m2", "m2dot"))
    u = ca.SX.sym("u", 2)
    a = m1 - q
    gamma = ca.sqrt(p.B**2 + p.C**2 - 2 * p.B * p.C * ca.cos(a))
    beta = p.r_d * m2 - (p.C - p.B)
    torque = p.kappa * p.B * p.C * ca.sin(a) * (1 + beta / gamma)
    alpha = p.servo_bandwidth
    rhs = ca.vertcat(
        qdot, (torque - p.damping * qdot) / p.inertia,
        m1dot, alpha**2 * (u[0] - m1) - 2 * alpha * m1dot,
        m2dot, alpha**2 * (u[1] - m2) - 2 * alpha * m2dot,
    )
    return Plant("maccepa", ca.vertcat(q, qdot, m1, m1dot, m2, m2dot), u, rhs,
                 ([-p.u1_max, 0.0], [p.u1_max, p.u2_max]),
                 control_names=("u_equilibrium", "u_pretension"), control_units=("rad", "rad"))
