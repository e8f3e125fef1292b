"""Iterative LQG (Todorov & Li 2005) with box-constrained controls (Tassa et al. 2014).

The OCP ``min_u w . xi`` (eq. 3/4) is solved by repeated backward Riccati
passes about a nominal trajectory and closed-loop forward rollouts
``u = clamp(u_bar + alpha k + K (x - x_bar))``.  Both passes are compiled CasADi
Functions (:mod:`ocp.ilqg_build`).  By default the accept/regularise logic below
runs inside CasADi too (:mod:`ocp.ilqg_fused`); ``fused=False`` runs the same
logic as a Python loop (the reference implementation).

Line search: the full step ``alpha = 1`` is tried first and accepted when its
actual decrease is at least ``full_step_ratio`` times the expected decrease
``-(alpha dV1 + alpha^2 dV2)``.  Otherwise all step lengths in ``line_search``
(1 down to 1e-3) are rolled out in one call, and of those whose actual decrease
is at least ``accept_ratio`` times the expected one the best (``pick="best"``)
or the longest (``pick="first"``) is taken.

Levenberg-Marquardt schedule on ``Q_uu + mu I`` (after Tassa, Erez & Todorov
2012), with ``f = mu_factor``:
- failed backward pass (not positive definite at some node) or no acceptable
  step: ``delta = max(delta f, f)``, ``mu = max(mu delta, mu_min)``;
- accepted full step: ``delta = min(delta / f, 1 / f)``,
  ``mu = max(mu delta, mu_min)`` (0 stays 0: an LQR is solved in one step);
- accepted short step ``alpha < 1``: the quadratic model overreaches, so
  ``mu = max(mu, mu_min) / alpha ** mu_power`` (a trust-region-like shrink).
``mu`` starts at ``mu_init`` (0) and, once switched on, stays at least
``mu_min``: a singular ``Q_uu`` (two muscles' co-contraction costs nothing)
would fail every unregularised pass.  ``mu > mu_max`` ends the solve as failed.

The solve converges when the expected decrease of a full step falls below
``tol * max(1, |cost|)``.  Non-finite rollouts or gains end it with
``success=False`` and a message.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from .ilqg_build import build_ilqg
from .ilqg_fused import LOG_ROWS, REASONS, STATE, build_chunks, layout, unpack
from .problem import OCP, OCPResult, initial_controls

__all__ = ["solve_ilqg"]

_DEFAULTS = {"max_iterations": 200, "tol": 1e-10, "mu_init": 0.0, "mu_min": 1e-4,
             "mu_max": 1e10, "mu_factor": 1.6, "mu_power": 1.0, "accept_ratio": 1e-4,
             "full_step_ratio": 0.5, "line_search": tuple(10.0 ** np.linspace(0, -3, 8)),
             "pick": "best", "fused": True}
_BUILD_KEYS = ("hessian", "second_order", "box_iterations", "box_line_search", "expand",
               "compile", "cache_dir")


_MIDPOINTS: dict = {}  # default initial controls as DM, per problem structure


def _np(dm: ca.DM) -> np.ndarray:
    """DM -> 2-D numpy array (the nonzeros route is the cheaper one for dense values)."""
    if dm.nnz() != dm.numel():
        return dm.full()
    return np.array(dm.nonzeros()).reshape(dm.shape, order="F")


class _Passes:
    """The compiled passes, called on CasADi DM values (no numpy round trips in the loop)."""

    def __init__(self, fns, w):
        self.fns, self.w = fns, ca.DM(w)
        self.N, self.nx, self.nu = fns.horizon, fns.nx, fns.nu
        self.x0 = None

    def forward(self, x0, Xb, Ub, K, k, alpha):
        X, U, xi, cost = self.fns.forward.call([x0, Xb, Ub, K, k, alpha, self.w])
        return X, U, xi, float(cost)

    def line_search(self, x0, Xb, Ub, K, k, alphas):
        costs = self.fns.line_search.call([x0, Xb, Ub, K, k, alphas, self.w])[0]
        return np.array(costs.nonzeros())

    def backward(self, X, U, k_prev, mu):
        K, k, status = self.fns.backward.call([X, U, k_prev, self.w, mu])
        dV1, dV2, n_fail, finite = status.nonzeros()
        return K, k, (dV1, dV2), int(n_fail), np.isfinite(finite + dV1 + dV2)


def _initial_trajectory(problem: OCP, passes: _Passes, initial_guess, x0: ca.DM):
    """Rollout of the initial guess: closed loop on a previous result's gains, else open loop."""
    N, nx, nu = passes.N, passes.nx, passes.nu
    zeros_K, zeros_k = ca.DM.zeros(nu, nx * N), ca.DM.zeros(nu, N)
    if isinstance(initial_guess, OCPResult) and initial_guess.K is not None:
        K_prev = np.asarray(initial_guess.K, float)
        x_prev = np.asarray(initial_guess.x, float)
        if K_prev.shape != (N, nu, nx) or x_prev.shape != (N + 1, nx):
            raise ValueError(f"initial_guess: K {K_prev.shape} / x {x_prev.shape} do not match "
                             f"horizon {N}, nx {nx}, nu {nu}")
        u_prev = initial_controls(problem, initial_guess)
        K_flat = np.transpose(K_prev, (1, 0, 2)).reshape(nu, N * nx)
        return passes.forward(x0, ca.DM(x_prev.T), ca.DM(u_prev.T), ca.DM(K_flat), zeros_k, 0.0)
    if initial_guess is None:
        if problem.structure not in _MIDPOINTS:
            _MIDPOINTS[problem.structure] = ca.DM(initial_controls(problem).T)
        u0 = _MIDPOINTS[problem.structure]
    else:
        u0 = ca.DM(initial_controls(problem, initial_guess).T)
    return passes.forward(x0, ca.DM.zeros(nx, N + 1), u0, zeros_K, zeros_k, 0.0)


def _solve_fused(chunks, passes, X, U, xi, cost, opt):
    """Run fused chunks of ILQG steps (:mod:`ocp.ilqg_fused`) until one reports done."""
    N, nx, nu = passes.N, passes.nx, passes.nu
    shapes = layout(N, nx, nu, xi.numel())
    init, chunks = chunks
    params = [opt["tol"], opt["mu_min"], opt["mu_max"], opt["mu_factor"], opt["accept_ratio"],
              opt["mu_power"], opt["max_iterations"], float(opt["pick"] == "best"),
              opt["full_step_ratio"]]
    fixed = ca.vertcat(passes.w, passes.x0, ca.DM(params))
    z = init.call([X, U, xi, cost, float(opt["mu_init"])])[0]
    done_at = sum(r * c for n, (r, c) in shapes[:STATE.index("done")])
    logs, M = [], 2
    while True:
        z, log = chunks[M].call([z, fixed])
        logs.append(log)
        z_np = np.array(z.nonzeros())
        if z_np[done_at]:
            break
        M = min(2 * M, max(chunks))
    get = unpack(z_np, shapes)
    rows = np.hstack([np.asarray(m) for m in logs])
    log = []
    for col in rows.T[rows[0] > 0]:
        entry = dict(zip(LOG_ROWS[1:], col[1:].tolist()))
        entry["iteration"], entry["accepted"] = int(entry["iteration"]), bool(entry["accepted"])
        if entry.pop("n_fail"):
            entry.update(expected=np.nan, actual=np.nan, note="Q_uu not PD")
        log.append(entry)
    reason = int(get["reason"][0, 0])
    message = REASONS[reason] + (f"={opt['mu_max']:g}" if reason == 3 else "")
    return (get["X"], get["U"], get["xi"], float(get["cost"][0, 0]), get["K"], get["k"], log,
            int(get["it"][0, 0]), reason == 1, message)


def solve_ilqg(problem: OCP, *, initial_guess=None, **options) -> OCPResult:
    """Solve ``problem`` by box-constrained ILQG.

    Parameters
    ----------
    problem : OCP
    initial_guess : OCPResult or array (N, nu), optional
        Warm start.  A result with gains ``K`` is rolled out in closed loop from
        the new ``x0`` (``u = u_prev + K (x - x_prev)``, clamped); otherwise its
        (or the array's) controls are rolled out open loop.  Default: the
        midpoint of the control box.
    **options
        Solver (module docstring): ``max_iterations`` (200), ``tol`` (1e-10),
        ``mu_init`` (0), ``mu_min`` (1e-4), ``mu_max`` (1e10), ``mu_factor``
        (1.6), ``mu_power`` (1), ``accept_ratio`` (1e-4), ``full_step_ratio``
        (0.5), ``line_search`` (8 step lengths, 1 to 1e-3), ``pick`` ("best"),
        ``fused`` (True).  Build (:func:`ocp.ilqg_build.build_ilqg`):
        ``hessian`` ("gauss-newton" or "exact"), ``second_order`` (False; the
        MACCEPA hitting task needs True), ``box_iterations``,
        ``box_line_search``, ``expand`` (True), ``compile`` (False: gcc, about
        20-40 s once per problem structure, cached on disk, then 3-4x faster
        solves; worth it from a few hundred solves, e.g. MWAL), ``cache_dir``.

    Returns
    -------
    OCPResult
        With ``K`` (N, nu, nx) and ``k`` (N, nu) of the last backward pass
        about the returned trajectory, and ``log``: one dict per iteration
        (``iteration, cost, expected, actual, mu, alpha, accepted``).
    """
    try:
        key = (problem.structure, tuple(sorted(
            (k, tuple(np.ravel(v)) if np.ndim(v) else v) for k, v in options.items())))
        hash(key)
    except TypeError:  # unhashable option value: validate and build without the cache
        key = None
    if key not in _PREPARED:
        prepared = _prepare(problem, options)
        if key is None:
            return _solve(problem, initial_guess, *prepared)
        _PREPARED[key] = prepared
    return _solve(problem, initial_guess, *_PREPARED[key])


_PREPARED: dict = {}


def _prepare(problem: OCP, options: dict):
    """Validate options and fetch the compiled functions (cached per structure and options)."""
    unknown = sorted(set(options) - set(_DEFAULTS) - set(_BUILD_KEYS))
    if unknown:
        raise ValueError(f"options: unknown ILQG option(s) {', '.join(unknown)}")
    opt = {**_DEFAULTS, **{k: v for k, v in options.items() if k in _DEFAULTS}}
    for name in ("tol", "mu_min", "mu_max", "accept_ratio"):
        if not (np.isfinite(opt[name]) and opt[name] >= 0):
            raise ValueError(f"{name}: must be finite and non-negative, got {opt[name]}")
    if opt["pick"] not in ("best", "first"):
        raise ValueError(f"pick: expected 'best' or 'first', got {opt['pick']!r}")
    if not opt["mu_factor"] > 1:
        raise ValueError(f"mu_factor: must exceed 1, got {opt['mu_factor']}")
    alphas = np.asarray(opt["line_search"], float).ravel()
    if alphas.size == 0 or not np.all((alphas > 0) & (alphas <= 1)):
        raise ValueError("line_search: step lengths must lie in (0, 1]")
    fns = build_ilqg(problem, n_alphas=alphas.size,
                     **{k: options[k] for k in _BUILD_KEYS if k in options})
    chunks = (build_chunks(fns, problem.basis.size, alphas, (id(fns), tuple(alphas)))
              if opt["fused"] else None)
    return opt, alphas, ca.DM(alphas).T, fns, chunks


def _solve(problem: OCP, initial_guess, opt, alphas, alpha_row, fns, chunks) -> OCPResult:
    t_start = time.perf_counter()
    passes = _Passes(fns, problem.weights)
    N, nx, nu = passes.N, passes.nx, passes.nu
    x0 = passes.x0 = ca.DM(problem.x0)
    X, U, xi, cost = _initial_trajectory(problem, passes, initial_guess, x0)
    log: list[dict] = []
    mu, delta, f = float(opt["mu_init"]), 1.0, float(opt["mu_factor"])
    k_prev = ca.DM.zeros(nu, N)
    K = k = None
    success, message, it = False, "maximum iterations reached", 0

    def increase(mu, delta):
        delta = max(delta * f, f)
        return max(mu * delta, opt["mu_min"]), delta

    if not (np.isfinite(cost) and np.all(np.isfinite(X.nonzeros()))):
        message = ("initial rollout is not finite (NaN/inf): the plant diverges under the "
                   "initial controls")
    elif opt["fused"]:
        X, U, xi, cost, K, k, log, it, success, message = _solve_fused(
            chunks, passes, X, U, xi, cost, opt)
    else:
        while True:
            K, k, dV, n_fail, finite = passes.backward(X, U, k_prev, mu)
            if not finite:
                message = "non-finite derivatives or gains (NaN/inf) about the nominal trajectory"
                break
            if n_fail:
                mu, delta = increase(mu, delta)
                log.append({"iteration": it, "cost": cost, "expected": np.nan, "actual": np.nan,
                            "mu": mu, "alpha": 0.0, "accepted": False,
                            "note": f"Q_uu not PD at {n_fail} nodes"})
                if mu > opt["mu_max"]:
                    message = (f"regularisation exceeded mu_max={opt['mu_max']:g}: Q_uu not "
                               "positive definite")
                    break
                continue
            if -(dV[0] + dV[1]) < opt["tol"] * max(1.0, abs(cost)):
                success, message = True, "converged: expected decrease below tol"
                break
            if it >= opt["max_iterations"]:
                break
            it += 1
            alpha = float(alphas[0])  # the full step first: accepted outright if its ratio is good
            Xn, Un, xin, cn = passes.forward(x0, X, U, K, k, alpha)
            expected, actual = -(alpha * dV[0] + alpha**2 * dV[1]), cost - cn
            accepted = bool(np.isfinite(cn) and expected > 0
                            and actual >= opt["full_step_ratio"] * expected)
            if not accepted:  # parallel search over all step lengths, in one call
                costs = passes.line_search(x0, X, U, K, k, alpha_row)
                exp_all = -(alphas * dV[0] + alphas**2 * dV[1])
                act_all = cost - costs
                ok = (np.isfinite(costs) & (exp_all > 0)
                      & (act_all >= opt["accept_ratio"] * exp_all))
                accepted = bool(ok.any())
                j = (int(np.argmax(np.where(ok, act_all, -np.inf))) if opt["pick"] == "best"
                     else int(np.argmax(ok))) if accepted else len(alphas) - 1
                alpha, expected, actual = float(alphas[j]), float(exp_all[j]), float(act_all[j])
                if accepted:
                    Xn, Un, xin, cn = passes.forward(x0, X, U, K, k, alpha)
            log.append({"iteration": it, "cost": cn if accepted else cost,
                        "expected": float(expected), "actual": float(actual), "mu": mu,
                        "alpha": alpha, "accepted": accepted})
            if accepted:
                X, U, xi, cost = Xn, Un, xin, cn
                k_prev = k  # warm start of the projected-Newton box-QP
                if alpha >= alphas[0]:
                    delta = min(delta / f, 1 / f)
                    mu = max(mu * delta, opt["mu_min"]) if mu > 0 else 0.0
                else:  # a short step: the quadratic model overreaches, shrink the step
                    mu = max(mu, opt["mu_min"]) / alpha ** opt["mu_power"]
            else:
                mu, delta = increase(mu, delta)
                if mu > opt["mu_max"]:
                    message = (f"line search failed and regularisation exceeded "
                               f"mu_max={opt['mu_max']:g}")
                    break
    elapsed = time.perf_counter() - t_start
    if K is not None:
        K = np.transpose((_np(K) if isinstance(K, ca.DM) else K).reshape(nu, N, nx), (1, 0, 2))
        k = (_np(k) if isinstance(k, ca.DM) else k).T
    X, U, xi = (_np(v) if isinstance(v, ca.DM) else v for v in (X, U, xi))
    return OCPResult(x=X.T, u=U.T, cost=float(cost), features=xi.ravel(),
                     success=success, message=message, iterations=it, solve_time=elapsed,
                     K=K, k=k, log=log, solver="ilqg")
