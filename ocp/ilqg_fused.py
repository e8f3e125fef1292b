"""ILQG iterations fused into CasADi Functions: the accept/regularise logic compiled too.

One *step* is the loop body of :func:`ocp.ilqg.solve_ilqg`: backward pass, one-call
line search, closed-loop rollout at the chosen step length, and the
Levenberg-Marquardt update, written with ``if_else`` so that it runs inside
CasADi.  ``mapaccum`` chains ``M`` steps into one *chunk*; Python calls chunks of
growing length (2, 4, 8, ...) until the solve is done, so it pays the call
overhead once per chunk instead of four times per iteration.  Frozen steps
after convergence leave the state unchanged.  One difference from the loops: on
convergence they still apply the last pass's full step (below ``tol``), this
does not, so its ``u`` can differ from theirs by up to ``|k|`` (4.8e-5 on the
README's pendulum), and its ``K, k`` are about its own returned trajectory.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["LOG_ROWS", "PARAMS", "REASONS", "STATE", "build_chunks", "layout", "pack", "unpack"]

# state carried from step to step; params are fixed per solve
STATE = ("X", "U", "k_prev", "K", "k", "xi", "cost", "mu", "delta", "done", "reason", "it")
PARAMS = ("tol", "mu_min", "mu_max", "mu_factor", "accept_ratio", "mu_power", "max_iterations",
          "pick_best", "full_step_ratio")
LOG_ROWS = ("active", "iteration", "cost", "expected", "actual", "mu", "alpha", "accepted",
            "n_fail")
REASONS = {1: "converged: expected decrease below tol",
           2: "non-finite derivatives or gains (NaN/inf) about the nominal trajectory",
           3: "regularisation exceeded mu_max",
           4: "maximum iterations reached"}

_CACHE: dict = {}


def _finite(v):
    return ca.fabs(v) < ca.inf  # false for NaN and +-inf


def _search(fns, nw: int, alphas: ca.DM) -> ca.Function:
    """Parallel line search: the best (or longest) acceptable step and its rollout."""
    N, nx, nu = fns.horizon, fns.nx, fns.nu
    x0, X, U = ca.MX.sym("x0", nx), ca.MX.sym("X", nx, N + 1), ca.MX.sym("U", nu, N)
    K, k, w = ca.MX.sym("K", nu, nx * N), ca.MX.sym("k", nu, N), ca.MX.sym("w", nw)
    dV1, dV2, cost, ratio, pick_best = (ca.MX.sym(n) for n in ("dV1", "dV2", "cost", "ratio",
                                                               "pick_best"))
    full = [ca.MX.sym(n, *shape) for n, shape in (("X1", (nx, N + 1)), ("U1", (nu, N)),
                                                   ("xi1", (nw, 1)), ("c1", (1, 1)))]
    A = alphas.numel()
    costs = fns.line_search(x0, X, U, K, k, alphas.T, w)[-1]  # costs only
    best_alpha, best_score, first_alpha = alphas[-1], -ca.inf, alphas[-1]
    best_expected = first_expected = -(alphas[-1] * dV1 + alphas[-1] ** 2 * dV2)
    best_actual = first_actual = cost - costs[A - 1]
    for j in reversed(range(A)):  # the best acceptable step, or the longest one
        a = float(alphas[j])
        expected = -(a * dV1 + a**2 * dV2)
        actual = cost - costs[j]
        ok = ca.logic_and(ca.logic_and(_finite(costs[j]), expected > 0), actual >= ratio * expected)
        better = ca.logic_and(ok, actual >= best_score)
        best_alpha = ca.if_else(better, a, best_alpha)
        best_expected = ca.if_else(better, expected, best_expected)
        best_actual = ca.if_else(better, actual, best_actual)
        best_score = ca.if_else(better, actual, best_score)
        first_alpha = ca.if_else(ok, a, first_alpha)
        first_expected = ca.if_else(ok, expected, first_expected)
        first_actual = ca.if_else(ok, actual, first_actual)
    alpha = ca.if_else(pick_best, best_alpha, first_alpha)
    Xn, Un, xin, cn = fns.forward(x0, X, U, K, k, alpha, w)
    ins = [x0, X, U, K, k, w, dV1, dV2, cost, ratio, pick_best] + full
    outs = [alpha, ca.if_else(pick_best, best_expected, first_expected),
            ca.if_else(pick_best, best_actual, first_actual), best_score > -ca.inf,
            Xn, Un, xin, cn]
    return ca.Function("ilqg_search", ins, outs)


def _take_full(search: ca.Function, alpha: float) -> ca.Function:
    """Same signature as ``search``: accept the already computed full step."""
    ins = [ca.MX.sym(search.name_in(i), search.sparsity_in(i)) for i in range(search.n_in())]
    dV1, dV2, cost = ins[6], ins[7], ins[8]
    X1, U1, xi1, c1 = ins[-4:]
    expected = -(alpha * dV1 + alpha**2 * dV2)
    return ca.Function("ilqg_full", ins, [alpha, expected, cost - c1, 1, X1, U1, xi1, c1])


def _step(fns, nw: int, alphas: ca.DM) -> ca.Function:
    N, nx, nu = fns.horizon, fns.nx, fns.nu
    shapes = {"X": (nx, N + 1), "U": (nu, N), "k_prev": (nu, N), "K": (nu, nx * N),
              "k": (nu, N), "xi": (nw, 1)}
    s = {name: ca.MX.sym(name, *shapes.get(name, (1, 1))) for name in STATE}
    w, x0, p = ca.MX.sym("w", nw), ca.MX.sym("x0", nx), ca.MX.sym("params", len(PARAMS))
    tol, mu_min, mu_max, f, ratio, power, max_it, pick_best, full_ratio = ca.vertsplit(p)
    mu, delta, cost = s["mu"], s["delta"], s["cost"]
    active = 1 - s["done"]

    K, k, status = fns.backward(s["X"], s["U"], s["k_prev"], w, mu)
    dV1, dV2, n_fail = status[0], status[1], status[2]
    finite = _finite(status[3] + dV1 + dV2)
    bw_ok = ca.logic_and(finite, n_fail == 0)
    converged = ca.logic_and(bw_ok, -(dV1 + dV2) < tol * ca.fmax(1, ca.fabs(cost)))
    searching = active * bw_ok * (1 - converged) * (s["it"] < max_it)

    # the full step first; the parallel search only when its ratio is poor (short-circuit)
    X1, U1, xi1, c1 = fns.forward(x0, s["X"], s["U"], K, k, float(alphas[0]), w)
    search = _search(fns, nw, alphas)
    pick = ca.Function.if_else("ilqg_pick", _take_full(search, float(alphas[0])), search)
    expected1 = -(float(alphas[0]) * dV1 + float(alphas[0]) ** 2 * dV2)
    full_ok = ca.logic_and(ca.logic_and(_finite(c1), expected1 > 0),
                           cost - c1 >= full_ratio * expected1)
    alpha, expected, actual, any_ok, Xn, Un, xin, cn = pick(
        full_ok, x0, s["X"], s["U"], K, k, w, dV1, dV2, cost, ratio, pick_best, X1, U1, xi1, c1)
    accepted = searching * any_ok

    new = dict(s)
    for name, value in (("X", Xn), ("U", Un), ("xi", xin), ("cost", cn)):
        new[name] = ca.if_else(accepted, value, s[name])
    new["k_prev"] = ca.if_else(accepted, k, s["k_prev"])  # projected-Newton warm start
    new["K"], new["k"] = ca.if_else(active, K, s["K"]), ca.if_else(active, k, s["k"])
    # Levenberg-Marquardt schedule (see ocp.ilqg): raise on failure, lower on full steps
    raise_ = active * ca.logic_or(1 - bw_ok, searching * (1 - any_ok))
    delta_up = ca.fmax(delta * f, f)
    mu_up = ca.fmax(mu * delta_up, mu_min)
    full = alpha >= float(alphas[0])
    delta_dn = ca.fmin(delta / f, 1 / f)
    mu_dn = ca.if_else(full, ca.if_else(mu > 0, ca.fmax(mu * delta_dn, mu_min), 0),
                       ca.fmax(mu, mu_min) / alpha**power)
    new["mu"] = ca.if_else(raise_, mu_up, ca.if_else(accepted, mu_dn, mu))
    new["delta"] = ca.if_else(raise_, delta_up, ca.if_else(accepted * full, delta_dn, delta))
    reason = ca.if_else(1 - finite, 2, ca.if_else(converged, 1, ca.if_else(
        new["mu"] > mu_max, 3, ca.if_else(s["it"] >= max_it, 4, 0))))
    stop = active * (reason > 0)
    new["reason"] = ca.if_else(stop, reason, s["reason"])
    new["done"] = ca.fmax(s["done"], stop)
    new["it"] = s["it"] + searching
    log = ca.vertcat(active, new["it"], new["cost"], expected, actual, mu, alpha, accepted, n_fail)
    ins = [s[n] for n in STATE] + [w, x0, p]
    live = ca.Function("ilqg_live", ins, [new[n] for n in STATE] + [log])
    frozen = ca.Function("ilqg_frozen", ins, [s[n] for n in STATE] + [ca.DM.zeros(log.shape)])
    skip = ca.Function.if_else("ilqg_if_active", live, frozen)  # done: skip all the work
    return ca.Function("ilqg_step", ins, skip(active, *ins))


def layout(N: int, nx: int, nu: int, nw: int) -> list[tuple[str, tuple[int, int]]]:
    """Shapes of the state entries, in :data:`STATE` order, packed column-major."""
    shapes = {"X": (nx, N + 1), "U": (nu, N), "k_prev": (nu, N), "K": (nu, nx * N),
              "k": (nu, N), "xi": (nw, 1)}
    return [(name, shapes.get(name, (1, 1))) for name in STATE]


def pack(state: dict, shapes) -> np.ndarray:
    """One flat vector (column-major, as CasADi's ``vec``) from the state entries."""
    return np.concatenate([np.reshape(np.asarray(state[n], float), shape).ravel(order="F")
                           for n, shape in shapes])


def unpack(z: np.ndarray, shapes) -> dict:
    out, offset = {}, 0
    for name, (r, c) in shapes:
        out[name] = z[offset:offset + r * c].reshape((r, c), order="F")
        offset += r * c
    return out


def build_chunks(fns, nw: int, alphas, key) -> tuple[ca.Function, dict[int, ca.Function]]:
    """The packed initial state ``(X, U, xi, cost, mu0) -> z`` and chunks of 2, 4, ..., 32
    fused steps ``(z, fixed) -> (z, log)``.

    ``z`` is the packed state (:func:`pack`), ``fixed = (w, x0, params)``: one
    input and one output each way keeps the Python call overhead minimal.
    """
    if key in _CACHE:
        return _CACHE[key]
    step = _step(fns, nw, ca.DM(alphas))
    shapes = layout(fns.horizon, fns.nx, fns.nu, nw)
    n_state, n_z = len(STATE), sum(r * c for _, (r, c) in shapes)
    z = ca.MX.sym("z", n_z)
    fixed = ca.MX.sym("fixed", nw + fns.nx + len(PARAMS))
    pieces, offset = [], 0
    for _, (r, c) in shapes:
        pieces.append(ca.reshape(z[offset:offset + r * c], r, c))
        offset += r * c
    w, x0, p = fixed[:nw], fixed[nw:nw + fns.nx], fixed[nw + fns.nx:]
    chunks = {}
    for M in (2, 4, 8, 16, 32):
        acc = step.mapaccum(f"ilqg_chunk{M}", M, n_state, {})
        res = acc(*pieces, *(ca.repmat(v, 1, M) for v in (w, x0, p)))
        final = [ca.vec(r[:, -c:]) for r, (_, (_, c)) in zip(res[:n_state], shapes)]
        chunks[M] = ca.Function(f"ilqg_chunk{M}", [z, fixed], [ca.vertcat(*final), res[n_state]],
                                ["z", "fixed"], ["z_next", "log"])
    dims = dict(shapes)
    X, U, xi = (ca.MX.sym(n, *dims[n]) for n in ("X", "U", "xi"))
    cost, mu0 = ca.MX.sym("cost"), ca.MX.sym("mu0")
    start = {"X": X, "U": U, "xi": xi, "cost": cost, "mu": mu0, "delta": ca.MX(1)}
    z0 = ca.vertcat(*[ca.vec(start.get(n, ca.MX.zeros(r, c))) for n, (r, c) in shapes])
    init = ca.Function("ilqg_initial_state", [X, U, xi, cost, mu0], [z0])
    _CACHE[key] = (init, chunks)
    return _CACHE[key]
