"""ILQG iterations fused into CasADi Functions: the accept/regularise logic compiled too.

One *step* is the loop body of :func:`ocp.ilqg.solve_ilqg`: backward pass, one-call
line search, closed-loop rollout at the chosen step length, and the
Levenberg-Marquardt update, written with ``if_else`` so that it runs inside
CasADi.  ``mapaccum`` chains ``M`` steps into one *chunk*; Python calls chunks of
growing length (2, 4, 8, ...) until the solve is done, so it pays the call
overhead once per chunk instead of four times per iteration.  Frozen steps
after convergence leave the state unchanged.
"""

from __future__ import annotations

import casadi as ca

__all__ = ["build_chunks", "STATE", "LOG_ROWS", "PARAMS", "REASONS"]

# state carried from step to step; params are fixed per solve
STATE = ("X", "U", "k_prev", "K", "k", "xi", "cost", "mu", "delta", "done", "reason", "it")
PARAMS = ("tol", "mu_min", "mu_max", "mu_factor", "accept_ratio", "mu_power", "max_iterations",
          "pick_best")
LOG_ROWS = ("active", "iteration", "cost", "expected", "actual", "mu", "alpha", "accepted",
            "n_fail")
REASONS = {1: "converged: expected decrease below tol",
           2: "non-finite derivatives or gains (NaN/inf) about the nominal trajectory",
           3: "regularisation exceeded mu_max",
           4: "maximum iterations reached"}

_CACHE: dict = {}


def _finite(v):
    return ca.fabs(v) < ca.inf  # false for NaN and +-inf


def _step(fns, nw: int, alphas: ca.DM) -> ca.Function:
    N, nx, nu = fns.horizon, fns.nx, fns.nu
    A = alphas.numel()
    shapes = {"X": (nx, N + 1), "U": (nu, N), "k_prev": (nu, N), "K": (nu, nx * N),
              "k": (nu, N), "xi": (nw, 1)}
    s = {name: ca.MX.sym(name, *shapes.get(name, (1, 1))) for name in STATE}
    w, x0, p = ca.MX.sym("w", nw), ca.MX.sym("x0", nx), ca.MX.sym("params", len(PARAMS))
    tol, mu_min, mu_max, f, ratio, power, max_it, pick_best = ca.vertsplit(p)
    mu, delta, cost = s["mu"], s["delta"], s["cost"]
    active = 1 - s["done"]

    K, k, status = fns.backward(s["X"], s["U"], s["k_prev"], w, mu)
    dV1, dV2, n_fail = status[0], status[1], status[2]
    finite = _finite(status[3] + dV1 + dV2)
    bw_ok = ca.logic_and(finite, n_fail == 0)
    converged = ca.logic_and(bw_ok, -(dV1 + dV2) < tol * ca.fmax(1, ca.fabs(cost)))
    searching = active * bw_ok * (1 - converged) * (s["it"] < max_it)

    costs = fns.line_search(x0, s["X"], s["U"], K, k, alphas.T, w)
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
    any_ok = best_score > -ca.inf
    alpha = ca.if_else(pick_best, best_alpha, first_alpha)
    expected = ca.if_else(pick_best, best_expected, first_expected)
    actual = ca.if_else(pick_best, best_actual, first_actual)
    Xn, Un, xin, cn = fns.forward(x0, s["X"], s["U"], K, k, alpha, w)
    accepted = searching * any_ok

    new = dict(s)
    for name, value in (("X", Xn), ("U", Un), ("xi", xin), ("cost", cn)):
        new[name] = ca.if_else(accepted, value, s[name])
    new["k_prev"] = ca.if_else(accepted, (1 - alpha) * k, s["k_prev"])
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
    return ca.Function("ilqg_step", [s[n] for n in STATE] + [w, x0, p],
                       [new[n] for n in STATE] + [log])


def build_chunks(fns, nw: int, alphas, key) -> dict[int, ca.Function]:
    """Chunks of 2, 4, ..., 32 fused ILQG steps: ``(state, w, x0, params) -> (state, log)``."""
    if key in _CACHE:
        return _CACHE[key]
    step = _step(fns, nw, ca.DM(alphas))
    n_state = len(STATE)
    chunks = {}
    for M in (2, 4, 8, 16, 32):
        acc = step.mapaccum(f"ilqg_chunk{M}", M, n_state, {})
        ins = [ca.MX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(step.n_in())]
        fixed = [ca.repmat(v, 1, M) for v in ins[n_state:]]
        res = acc(*ins[:n_state], *fixed)
        final = [r[:, -ins[i].shape[1]:] for i, r in enumerate(res[:n_state])]
        chunks[M] = ca.Function(f"ilqg_chunk{M}", ins, final + [res[n_state]])
    _CACHE[key] = chunks
    return chunks
