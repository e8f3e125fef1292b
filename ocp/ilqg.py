"""Iterative LQG (Todorov & Li 2005) with box-constrained controls (Tassa et al. 2014).

The OCP ``min_u w . xi`` (eq. 3/4) is solved by repeated backward Riccati
passes about a nominal trajectory and closed-loop forward rollouts
``u = clamp(u_bar + alpha k + K (x - x_bar))``.  Both passes are compiled CasADi
Functions (:mod:`ocp.ilqg_build`), evaluated on numpy arrays bound to CasADi
``FunctionBuffer``s (:mod:`ocp.ilqg_loop`: about 5 us per call, no conversions);
the accept/regularise logic below is a Python loop (:func:`ocp.ilqg_loop.run_loop`) or,
when the passes are compiled, the same loop in C (:mod:`ocp.ilqg_native`, the default:
bit-identical iterates, 1.1-1.45x faster solves on the hitting tasks).  ``fused=True`` runs the same
logic inside CasADi (:mod:`ocp.ilqg_fused`), in chunks of several iterations,
except that it does not apply the converged pass's last step; the MX virtual
machine makes it slower than the buffered loop.

Line search: the full step ``alpha = 1`` is tried first and accepted when its
actual decrease is at least ``full_step_ratio`` times the expected decrease
``-(alpha dV1 + alpha^2 dV2)``.  Otherwise the other step lengths in
``line_search`` (down to 1e-3) are rolled out longest first, and of those (the
full step included) whose actual decrease is at least ``accept_ratio`` times
the expected one the best (``pick="best"``) or the longest (``pick="first"``)
is taken.  The scan stops once the decrease falls below the best acceptable
one so far: the same step as rolling out the whole grid in all 717 searches of
the hitting benchmark (the decrease is unimodal along it), after 2.9-4.2
rollouts instead of 7.  Two candidate slots alternate, so the best is never
copied.  (The fused loop still rolls out the whole grid in one call.)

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
would fail every unregularised pass.  A node where ``Q_uu + mu I`` is still not
positive definite is shifted alone (``node_shift``, a Gershgorin bound), so
the pass does not fail; with ``node_shift=False`` it fails and raises ``mu``
(on MACCEPA a third of the passes failed that way).  ``mu > mu_max`` ends the solve as failed.

Levers measured without a gain in iterations (other ``mu`` schedules, continuation in eps,
IRLS curvature, exact Hessians, line-search variants, trust boxes, multiple shooting)
and the per-call costs are in ``docs/evidence.md`` (ILQG's levers).

The solve converges when the expected decrease of a full step falls below
``tol * max(1, |cost|)``; a looser ``tol`` buys little (1e-8: 1-3 iterations
fewer) and 1e-7 already misses DMS by 2e-4 on MACCEPA.  Non-finite rollouts or gains end it with
``success=False`` and a message.
"""

from __future__ import annotations

import os
import reprlib
import time

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from .ilqg_build import build_ilqg
from .ilqg_fused import LOG_ROWS, REASONS, STATE, build_chunks, layout, unpack
from .ilqg_loop import Workspace, run_loop, workspace
from .ilqg_native import native_loop, pack_options, run_native
from .problem import OCP, OCPResult, check_problem, initial_controls, scalar

__all__ = ["solve_ilqg"]

_DEFAULTS = {"max_iterations": 200, "tol": 1e-10, "mu_init": 0.0, "mu_min": 1e-4,
             "mu_max": 1e10, "mu_factor": 1.6, "mu_power": 1.0, "accept_ratio": 1e-4,
             "full_step_ratio": 0.5, "line_search": tuple(10.0 ** np.linspace(0, -3, 8)),
             "pick": "best", "fused": False, "native": True}
_BUILD_KEYS = ("hessian", "second_order", "box_iterations", "box_line_search", "expand",
               "compile", "cache_dir", "node_shift")


_MIDPOINTS: dict = {}  # default initial controls (flat), per problem structure


def _initial_trajectory(problem: OCP, ws: Workspace, initial_guess) -> None:
    """Roll out the initial guess into ``ws``: closed loop on a previous result's gains,
    else open loop."""
    N, nx, nu = ws.N, ws.nx, ws.nu
    if isinstance(initial_guess, OCPResult) and initial_guess.K is not None:
        K_prev = np.asarray(initial_guess.K, float)
        x_prev = np.asarray(initial_guess.x, float)
        if K_prev.shape != (N, nu, nx) or x_prev.shape != (N + 1, nx):
            raise ValueError(f"initial_guess: K {K_prev.shape} / x {x_prev.shape} do not match "
                             f"horizon {N}, nx {nx}, nu {nu}")
        for name, arr in (("K", K_prev), ("x", x_prev)):
            if not np.all(np.isfinite(arr)):  # NaN gains would clamp every control to a bound
                raise ValueError(f"initial_guess: its {name} contains NaN or inf")
        u_prev = initial_controls(problem, initial_guess)
        # column-major (nu, N*nx) with block t = K[t]: flat index i + nu*(j + nx*t)
        ws.rollout(x_prev.ravel(), u_prev.ravel(), np.transpose(K_prev, (0, 2, 1)).ravel())
        return
    if initial_guess is None:
        if problem.structure not in _MIDPOINTS:
            _MIDPOINTS[problem.structure] = initial_controls(problem).ravel()
        u0 = _MIDPOINTS[problem.structure]
    else:
        u0 = initial_controls(problem, initial_guess).ravel()
    ws.rollout(0.0, u0, 0.0)


def _solve_fused(chunks, ws: Workspace, opt):
    """Run fused chunks of ILQG steps (:mod:`ocp.ilqg_fused`) until one reports done."""
    N, nx, nu = ws.N, ws.nx, ws.nu
    shapes = layout(N, nx, nu, ws.nw)
    init, chunks = chunks
    params = [opt["tol"], opt["mu_min"], opt["mu_max"], opt["mu_factor"], opt["accept_ratio"],
              opt["mu_power"], opt["max_iterations"], float(opt["pick"] == "best"),
              opt["full_step_ratio"]]
    fixed = ca.DM(np.concatenate([ws.w, ws.x0, params]))
    X, U = ca.DM(ws.X.reshape((nx, N + 1), order="F")), ca.DM(ws.U.reshape((nu, N), order="F"))
    z = init.call([X, U, ca.DM(ws.xi), float(ws.cost[0]), float(opt["mu_init"])])[0]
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
    for name in ("X", "U", "xi", "K", "k"):
        np.copyto(getattr(ws, name), get[name].ravel(order="F"))
    ws.cost[0] = get["cost"][0, 0]
    return log, int(get["it"][0, 0]), reason == 1, message


def solve_ilqg(problem: OCP, *, initial_guess: OCPResult | ArrayLike | None = None,
               **options) -> OCPResult:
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
        ``fused`` (False), ``native`` (True: the loop in C when the passes are
        compiled; False: the Python loop, same iterates).
        Build (:func:`ocp.ilqg_build.build_ilqg`):
        ``hessian`` ("gauss-newton" or "exact"), ``second_order`` (False; the
        MACCEPA hitting task needs True or "rhs", "rhs" is faster), ``box_iterations``,
        ``box_line_search``, ``expand`` (not ``compile``), ``node_shift`` (True),
        ``compile`` (default: True when ``gcc`` is on the PATH, C code cached on disk;
        its build times and speed-ups are in ``build_ilqg``'s docstring; False: CasADi's
        SX virtual machine), ``cache_dir``.

    The compiled functions of each problem structure (plant, basis, dt, horizon, build
    options) stay loaded for the life of the process, as DMS's solvers do per thread:
    a sweep over many plant parameter values keeps one set per value (60 pendulums
    solved by both solvers held 106 MB more).  Weights and ``x0`` are parameters, so
    MWAL and the studies reuse one.

    Returns
    -------
    OCPResult
        With ``K`` (N, nu, nx) and ``k`` (N, nu) of the last backward pass (about
        the trajectory before the converged step, see :class:`ocp.OCPResult`),
        and ``log``: one dict per iteration (``iteration, cost, expected, actual,
        mu, alpha, accepted``).
    """
    check_problem(problem)
    try:  # bools apart from numbers: fused=1 must not find fused=True's validated entry
        key = (problem.structure, tuple(sorted(
            (k, isinstance(v, (bool, np.bool_)), tuple(np.ravel(v)) if np.ndim(v) else v)
            for k, v in options.items())))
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
    if problem.plant.nu == 0:
        raise ValueError(f"plant: {problem.plant.name!r} has no controls (nu = 0); ILQG "
                         f"optimises controls, and there is nothing to optimise")
    opt = {**_DEFAULTS, **{k: v for k, v in options.items() if k in _DEFAULTS}}
    for name in ("tol", "mu_max", "accept_ratio", "mu_init", "mu_power", "full_step_ratio",
                 "mu_min", "mu_factor", "max_iterations"):
        if not isinstance(opt[name], (int, float, np.integer, np.floating)) \
                or isinstance(opt[name], bool):
            raise ValueError(f"{name}: must be a number, got {opt[name]!r}")
    for name in ("tol", "mu_max", "accept_ratio", "mu_init", "mu_power", "full_step_ratio"):
        if not (np.isfinite(opt[name]) and opt[name] >= 0):
            raise ValueError(f"{name}: must be finite and non-negative, got {opt[name]}")
    if not (np.isfinite(opt["mu_min"]) and opt["mu_min"] > 0):  # 0 would never leave mu = 0
        raise ValueError(f"mu_min: must be finite and positive (a failed pass raises mu to at "
                         f"least mu_min), got {opt['mu_min']}")
    m = opt["max_iterations"]
    if not (np.isfinite(m) and m >= 0 and m == int(m)):
        raise ValueError(f"max_iterations: must be a non-negative integer, got {m}")
    for name in ("fused", "native"):
        if not isinstance(opt[name], (bool, np.bool_)):
            raise ValueError(f"{name}: expected True or False, got {opt[name]!r}")
    _check_build_options(options)
    if opt["pick"] not in ("best", "first"):
        raise ValueError(f"pick: expected 'best' or 'first', got {opt['pick']!r}")
    if not opt["mu_factor"] > 1:
        raise ValueError(f"mu_factor: must exceed 1, got {opt['mu_factor']}")
    try:
        alphas = np.asarray(opt["line_search"], float).ravel()
    except (TypeError, ValueError):
        alphas = np.empty(0)
    if alphas.size == 0 or not np.all((alphas > 0) & (alphas <= 1)):
        raise ValueError(f"line_search: step lengths must lie in (0, 1], got "
                         f"{reprlib.repr(opt['line_search'])}")
    # only the fused loop rolls out the whole grid in one call; the buffered one scans
    fns = build_ilqg(problem, n_alphas=alphas.size if opt["fused"] else 0,
                     **{k: options[k] for k in _BUILD_KEYS if k in options})
    chunks = (build_chunks(fns, problem.basis.size, alphas, (id(fns), tuple(alphas)))
              if opt["fused"] else None)
    native = ((native_loop(fns.library), pack_options(opt, alphas))
              if opt["native"] and fns.library else None)
    return opt, alphas, fns, chunks, native


def _check_build_options(options: dict) -> None:
    """The checks of :func:`ocp.ilqg_build.build_ilqg` that it leaves to ``int()`` and
    ``os.path``, and ``second_order``'s bool (1 is not True)."""
    for name in ("box_iterations", "box_line_search"):
        v = scalar(options.get(name, 1))
        if not isinstance(v, (int, float, np.integer, np.floating)) or isinstance(v, bool) \
                or not (np.isfinite(v) and v >= 1 and v == int(v)):
            raise ValueError(f"{name}: must be a positive integer, got {v!r}")
    v = options.get("second_order", False)
    if not (isinstance(v, (bool, np.bool_)) or (isinstance(v, str) and v == "rhs")):
        raise ValueError(f"second_order: expected False, True or 'rhs', got {v!r}")
    v = options.get("cache_dir")
    if not (v is None or isinstance(v, (str, os.PathLike))):
        raise ValueError(f"cache_dir: must be a folder path (str or os.PathLike) or None, "
                         f"got {type(v).__name__} {v!r}")


def _solve(problem: OCP, initial_guess, opt, alphas, fns, chunks, native) -> OCPResult:
    t_start = time.perf_counter()
    ws = workspace(fns, problem.basis.size)
    N, nx, nu = ws.N, ws.nx, ws.nu
    ws.x0[:], ws.w[:] = problem.x0, problem.weights
    _initial_trajectory(problem, ws, initial_guess)
    K = k = None
    if not (np.isfinite(ws.cost[0]) and np.all(np.isfinite(ws.X))):
        log, it, success = [], 0, False
        message = ("initial rollout is not finite (NaN/inf): the plant diverges under the "
                   "initial controls")
    elif opt["fused"]:
        log, it, success, message = _solve_fused(chunks, ws, opt)
    elif native is not None:
        log, it, success, message = run_native(ws, opt, native[1], native[0])
    else:
        log, it, success, message = run_loop(ws, opt, alphas)
    if (np.isfinite(ws.cost[0]) and np.all(np.isfinite(ws.X)) and np.all(np.isfinite(ws.K))
            and np.all(np.isfinite(ws.k))):  # gains of the last pass, if usable
        K = ws.K.reshape((N, nx, nu)).transpose(0, 2, 1).copy()
        k = ws.k.reshape((N, nu)).copy()
    x, u = ws.X.reshape((N + 1, nx)).copy(), ws.U.reshape((N, nu)).copy()
    elapsed = time.perf_counter() - t_start
    return OCPResult(x=x, u=u, cost=float(ws.cost[0]), features=ws.xi.copy(),
                     success=success, message=message, iterations=it, solve_time=elapsed,
                     K=K, k=k, log=log, solver="ilqg")
