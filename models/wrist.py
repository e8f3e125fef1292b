"""Human wrist with two antagonistic Kelvin-Voigt muscles, eqs. (14)-(16).

Sign convention: muscle 1 (moment arm +0.025 m) is the flexor that drives ``q``
positive, muscle 2 (moment arm -0.025 m) the extensor that drives it negative.
Activation shortens a muscle's rest length (``g_r < 0``), so it pulls.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import casadi as ca

from .plant import Plant, check_parameters

__all__ = ["WristParameters", "wrist"]


@dataclass(frozen=True)
class WristParameters:
    """Katayama & Kawato (1993) muscle model for a 1-DOF joint (values: notes.md)."""

    moment_arm: float = 0.025      # m, A = (a, -a); paper eq. (14)
    k0: float = 810.8              # N/m, intrinsic stiffness; K&K 1993
    gk: float = 1621.6             # N/m per unit activation; K&K 1993
    b0: float = 54.1               # N s/m, intrinsic damping; K&K 1993
    gb: float = 108.1              # N s/m per unit activation; K&K 1993
    gr: float = -0.05              # m per unit activation; rest length shortens
    lm_minus_l0: float = 0.0       # m, muscle length at q = 0 minus rest offset
    inertia: float = 4.51e-3       # kg m^2, hand + paddle (0.5 kg at 0.19 m)
    friction: float = 0.005        # N m s/rad, joint viscous friction
    damping_scale: float = 1.0     # multiplies B(u); 1.5 is the paper's wrong model


def wrist(damping_scale: float = 1.0, **params) -> Plant:
    """Wrist plant, state ``(q, qdot)`` [rad, rad/s], activations ``u`` in ``[0, 1]^2``.

    ``damping_scale=1.5`` gives the paper's "incorrect" model ``B'(u) = 1.5 B(u)``.
    Any field of :class:`WristParameters` may be overridden by keyword.
    """
    names = {f.name for f in fields(WristParameters)}
    unknown = sorted(set(params) - names)
    if unknown:
        raise ValueError(f"wrist: unknown parameter(s) {', '.join(unknown)}")
    p = WristParameters(damping_scale=damping_scale, **params)
    check_parameters("wrist", asdict(p), positive=("inertia", "moment_arm"),
                     non_negative=("k0", "b0", "friction", "damping_scale"))
    q, qdot = ca.SX.sym("q"), ca.SX.sym("qdot")
    u = ca.SX.sym("u", 2)
    A = ca.DM([p.moment_arm, -p.moment_arm])
    length = p.lm_minus_l0 - A * q                   # l(q) - l0
    length_rate = -A * qdot
    rest = p.gr * u                                  # l_r(u) - l0
    K = p.k0 + p.gk * u
    B = p.damping_scale * (p.b0 + p.gb * u)
    tension = K * (rest - length) - B * length_rate  # eq. (15)
    torque = -ca.dot(A, tension)                     # eq. (14)
    rhs = ca.vertcat(qdot, (torque - p.friction * qdot) / p.inertia)
    return Plant("wrist", ca.vertcat(q, qdot), u, rhs, ([0.0, 0.0], [1.0, 1.0]),
                 control_names=("u_flexor", "u_extensor"), control_units=("-", "-"))
