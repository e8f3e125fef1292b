"""Direct multiple shooting with IPOPT (``casadi.nlpsol``).

The NLP is built once per problem structure (plant, basis, dt, horizon,
integrator) with the weights and ``x0`` as parameters, then reused for every
call: MWAL and the studies solve the same structure hundreds of times.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from .problem import OCP, OCPResult, initial_controls

__all__ = ["solve_dms"]

_NLP_CACHE: dict = {}
_DEFAULT_IPOPT = {"tol": 1e-10, "max_iter": 3000, "print_level": 0}


def _build(problem: OCP, ipopt: dict) -> ca.Function:
    plant, basis, N = problem.plant, problem.basis, problem.horizon
    nx, nu, dt = plant.nx, plant.nu, problem.dt
    X = ca.SX.sym("X", nx, N + 1)
    U = ca.SX.sym("U", nu, N)
    w = ca.SX.sym("w", basis.size)
    x0 = ca.SX.sym("x0", nx)
    hf, lf = basis.functions(nx, nu)
    step = problem.step.map(N)
    running = lf.map(N)(X[:, :-1], U, (X[:, 1:] - X[:, :-1]) / dt)
    xi = ca.vertcat(hf(X[:, -1]), ca.sum2(running) * dt)
    defects = ca.vertcat(X[:, 0] - x0, ca.vec(X[:, 1:] - step(X[:, :-1], U)))
    nlp = {"x": ca.vertcat(ca.vec(X), ca.vec(U)), "p": ca.vertcat(w, x0),
           "f": ca.dot(w, xi), "g": defects}
    opts = {"expand": True, "print_time": False, "ipopt": ipopt}
    opts["ipopt"].setdefault("sb", "yes")
    return ca.nlpsol(f"dms_{plant.name}_{N}", "ipopt", nlp, opts)


def solve_dms(problem: OCP, *, initial_guess=None, **ipopt_options) -> OCPResult:
    """Solve ``problem`` by direct multiple shooting with IPOPT.

    Parameters
    ----------
    problem : OCP
    initial_guess : OCPResult or array (N, nu), optional
        Controls to start from; the states are their rollout.  Default: the
        midpoint of the control box.
    **ipopt_options
        Passed to IPOPT (defaults: ``tol=1e-10``, ``max_iter=3000``, silent).

    Returns
    -------
    OCPResult
        ``x`` is the rollout of the optimal ``u``; ``success`` and ``message``
        are IPOPT's.
    """
    ipopt = {**_DEFAULT_IPOPT, **ipopt_options}
    key = (problem.structure, tuple(sorted((k, repr(v)) for k, v in ipopt.items())))
    if key not in _NLP_CACHE:
        _NLP_CACHE[key] = _build(problem, dict(ipopt))
    solver = _NLP_CACHE[key]
    plant, N = problem.plant, problem.horizon
    u0 = initial_controls(problem, initial_guess)
    x_guess = problem.rollout(u0)
    if not np.all(np.isfinite(x_guess)):
        x_guess = np.tile(problem.x0, (N + 1, 1))
    lo, hi = plant.control_bounds
    nX = plant.nx * (N + 1)
    lbx = np.concatenate([np.full(nX, -np.inf), np.tile(lo, N)])
    ubx = np.concatenate([np.full(nX, np.inf), np.tile(hi, N)])
    t0 = time.perf_counter()
    sol = solver(x0=np.concatenate([x_guess.ravel(), u0.ravel()]),
                 p=np.concatenate([problem.weights, problem.x0]),
                 lbx=lbx, ubx=ubx, lbg=0, ubg=0)
    elapsed = time.perf_counter() - t0
    stats = solver.stats()
    z = np.asarray(sol["x"]).ravel()
    u = np.clip(z[nX:].reshape(N, plant.nu), lo, hi)
    x, cost, xi = problem.evaluate(u)
    ok = bool(stats.get("success", False)) and bool(np.isfinite(cost))
    message = stats.get("return_status", "unknown")
    if not np.isfinite(cost):
        message = f"{message}; rollout of the solution is not finite"
    return OCPResult(x=x, u=u, cost=cost, features=xi, success=ok, message=message,
                     iterations=int(stats.get("iter_count", -1)), solve_time=elapsed,
                     solver="dms")
