"""ILQG's backward node: its value update is Tassa et al.'s, on every box-QP path.

The node computes ``Vxx = Qxx + (Qux - delta K)' K`` (and reads ``Vxx`` by its upper
triangle), which equals ``Qxx + K'(Quu K + Qux) + Qux' K`` only because ``K`` solves
the free rows of ``(Quu + delta I) K = -Qux`` and is 0 on the clamped ones.  Checked
here against that formula, with ``Q`` built in numpy from the node's own derivatives.
"""

import casadi as ca
import numpy as np
import pytest

from models import point_mass, wrist
from models.plant import Plant
from ocp import OCP, hitting_basis, quadratic_basis
from ocp import ilqg_build as build

OPTS = {"hessian": "gauss-newton", "second_order": "rhs", "box_iterations": 30,
        "box_line_search": 20}


def _chain(nu, bounded):
    """nu controls pushing a mass: ``qdot' = sum_i u_i``, each bounded or not."""
    q, qdot, u = ca.SX.sym("q"), ca.SX.sym("qdot"), ca.SX.sym("u", nu)
    lo = [-1.0 if bounded else -np.inf] * nu
    hi = [1.0 if bounded else np.inf] * nu
    return Plant(f"chain{nu}", ca.vertcat(q, qdot), u,
                 ca.vertcat(qdot, ca.sum1(u) - 0.1 * ca.sin(q)), (lo, hi))


CASES = {  # plant, basis: each box-QP path of ocp/ilqg_boxqp.py
    "2-D closed form (wrist)": (wrist(), hitting_basis(np.deg2rad(30.0), 0.01, 0.15)),
    "unconstrained Cholesky": (point_mass(0.05), quadratic_basis()),
    "active-set enumeration": (_chain(3, True), quadratic_basis()),
    "projected Newton": (_chain(5, True), quadratic_basis()),
}


def _reference(problem, opts, Vx, Vxx, x, u, w, K, k):
    """Tassa et al.'s value update from Q built in numpy."""
    plant, basis = problem.plant, problem.basis
    nx, nu = plant.nx, plant.nu
    xs, us, ws, vs = (ca.SX.sym(n, m) for n, m in (("x", nx), ("u", nu), ("w", basis.size),
                                                  ("Vx", nx)))
    _, cz, czz, fz = build._node_derivatives(problem.step, plant.dynamics, basis, problem.dt,
                                            opts["hessian"], opts["second_order"], xs, us,
                                            ws[basis.n_terminal:], vs)
    cz, czz, fz = (np.array(v) for v in ca.Function("d", [xs, us, ws, vs], [cz, czz, fz])(
        x, u, w, Vx))
    fx, fu = fz[:, :nx], fz[:, nx:]
    Qx, Qu = cz[:nx, 0] + fx.T @ Vx, cz[nx:, 0] + fu.T @ Vx
    Qzz = czz + fz.T @ Vxx @ fz
    Qxx, Qux, Quu = Qzz[:nx, :nx], Qzz[nx:, :nx], Qzz[nx:, nx:]
    return (Qx + K.T @ (Quu @ k + Qu) + Qux.T @ k,
            Qxx + K.T @ (Quu @ K + Qux) + Qux.T @ K)


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("node_shift", [True, False])
def test_the_value_update_is_tassas_on_every_box_qp_path(case, node_shift):
    plant, basis = CASES[case]
    nx, nu = plant.nx, plant.nu
    problem = OCP(plant, basis, np.full(basis.size, 1.0 / basis.size), np.zeros(nx), 0.02, 5)
    opts = {**OPTS, "node_shift": node_shift}
    node = build._backward_node(problem, opts)
    rng = np.random.default_rng(len(case) + node_shift)
    lo, hi = (np.where(np.isfinite(b), b, s) for b, s in zip(plant.control_bounds, (-2, 2)))
    tested = 0
    for draw in range(40):
        A = rng.normal(size=(nx, nx))
        # a negative-definite Vxx makes Quu indefinite: the node shift (delta = mu + shift)
        sign = -1.0 if node_shift and draw % 3 == 0 else 1.0
        Vxx = sign * (A @ A.T) * 10.0 ** rng.uniform(-1, 2)
        Vx, x = rng.normal(size=nx), rng.normal(size=nx) * 0.5
        u = rng.uniform(lo, hi)
        w = rng.uniform(0.1, 1.0, basis.size)
        mu = (0.0, 0.3, 3.0)[draw % 3]
        Vx_new, Vxx_new, K, k, _, fail = (np.array(v) for v in node(
            Vx, Vxx, x, u, np.zeros(nu), w, mu))
        if fail.item():  # not positive definite (node_shift=False): the pass is redone
            continue
        ref_x, ref_xx = _reference(problem, opts, Vx, Vxx, x, u, w, K, k.ravel())
        scale = 1.0 + np.abs(ref_xx).max()
        np.testing.assert_allclose(Vxx_new, ref_xx, rtol=1e-9, atol=1e-10 * scale)
        np.testing.assert_allclose(Vx_new.ravel(), ref_x, rtol=1e-9,
                                   atol=1e-10 * (1 + np.abs(ref_x).max()))
        tested += 1
    assert tested >= 20
