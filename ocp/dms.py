"""Direct multiple shooting with IPOPT (``casadi.nlpsol``).

The NLP is built once per problem structure (plant, basis, dt, horizon,
integrator) with the weights and ``x0`` as parameters, then reused for every
call: MWAL and the studies solve the same structure hundreds of times.
The cache is per thread: one IPOPT instance called from two threads at once
corrupts its memory and kills the process (SIGSEGV/SIGABRT), so each thread
(e.g. of a Dask worker) builds its own.
"""

from __future__ import annotations

import re
import reprlib
import shutil
import subprocess
import threading
import time

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from .ilqg_gcc import build_library, default_cache_dir, gcc_failure, generated_code
from .problem import OCP, OCPResult, check_problem, initial_controls, scalar

__all__ = ["solve_dms"]

_LOCAL = threading.local()  # this thread's solvers, keyed by structure and options
_BUILD_LOCK = threading.Lock()  # one build at a time (shared plant/basis caches)
_DEFAULT_IPOPT = {"tol": 1e-10, "max_iter": 3000, "print_level": 0}
# IPOPT's integer options that users set; CasADi truncates a float given for one
# (max_iter=2.5 runs 2 iterations) and IPOPT has no boolean options ("yes"/"no")
_INTEGER_IPOPT = ("max_iter", "print_level", "acceptable_iter", "max_soc", "max_resto_iter",
                  "limited_memory_max_history", "max_refinement_steps", "min_refinement_steps",
                  "watchdog_shortened_iter_trigger", "print_frequency_iter")
# IPOPT's common real-valued options: a string there is CasADi's unnamed "type mismatch"
_REAL_IPOPT = ("tol", "acceptable_tol", "constr_viol_tol", "dual_inf_tol", "compl_inf_tol",
               "acceptable_constr_viol_tol", "acceptable_dual_inf_tol",
               "acceptable_compl_inf_tol", "acceptable_obj_change_tol", "max_cpu_time",
               "max_wall_time", "mu_init", "bound_push", "bound_frac", "bound_relax_factor",
               "obj_scaling_factor", "nlp_scaling_max_gradient")


def _check_ipopt_options(options: dict) -> dict:
    """The options with 0-d arrays as Python scalars; refuses what CasADi would silently
    convert (booleans, fractions for integers) and, naming the option, values that no IPOPT
    option takes or of the wrong kind."""
    checked = {}
    for name, value in options.items():
        value = scalar(value)
        if isinstance(value, (bool, np.bool_)):
            raise ValueError(f"ipopt_options: {name}={value!r}; IPOPT has no boolean options "
                             f"(its switches take 'yes' or 'no')")
        if isinstance(value, np.generic):  # np.float64, np.str_: CasADi takes Python's types
            value = value.item()
        if not isinstance(value, (int, float, str)):
            raise ValueError(f"ipopt_options: {name} = {reprlib.repr(value)} is not an IPOPT "
                             f"option value (a number or a string); solve_dms's own keywords "
                             f"are initial_guess and compile")
        checked[name] = value
        if name in _REAL_IPOPT and isinstance(value, str):
            raise ValueError(f"ipopt_options: {name} must be a number, got {value!r}")
        if isinstance(value, (float, np.floating)) and not np.isfinite(value):
            # tol=nan "solves to acceptable level" and tol=inf stops at once, both successes
            raise ValueError(f"ipopt_options: {name} must be finite, got {value!r}")
        if name in _INTEGER_IPOPT and not (isinstance(value, (int, np.integer))
                                           or (isinstance(value, (float, np.floating))
                                               and float(value).is_integer())):
            raise ValueError(f"ipopt_options: {name} must be an integer, got {value!r}")
    return checked


def _compiled(solver: ca.Function, opts: dict) -> ca.Function:
    """``solver``'s NLP functions compiled to C by gcc, for IPOPT.

    The oracle and its derivatives are generated as CasADi code in a temporary folder and
    built into a library on disk (:func:`ocp.ilqg_gcc.build_library`, cached by a hash of
    the code, like ILQG's passes; 6-15 s of gcc once per structure), which ``nlpsol``
    loads.  CasADi's own JIT would leave its C sources in the working folder.
    """
    if shutil.which("gcc") is None:
        raise RuntimeError("compile: solve_dms(compile=True) needs gcc on the PATH")

    def named(name, fn):  # nlpsol finds the library's functions by these names
        ins = fn.mx_in()
        return ca.Function(name, ins, fn.call(ins), fn.name_in(), fn.name_out())

    fns = [named("nlp", solver.oracle())] + [named(n, solver.get_function(n))
                                             for n in solver.get_function()]
    try:
        lib = build_library(generated_code(fns, "dms_nlp"), default_cache_dir(), "dms_nlp",
                            flags=("-O2", "-march=native"))
    except (OSError, subprocess.CalledProcessError) as error:
        raise RuntimeError(f"compile: gcc failed ({gcc_failure(error)})") from error
    return ca.nlpsol(solver.name(), "ipopt", lib, opts)


def _build(problem: OCP, ipopt: dict, compile: bool = False) -> ca.Function:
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
    try:
        solver = ca.nlpsol(f"dms_{plant.ident}_{N}", "ipopt", nlp, opts)
    except RuntimeError as error:  # e.g. "No such IPOPT option: foo"
        reason = re.sub(r"^.*?\.cpp:\d+:\s*", "", str(error).strip().splitlines()[-1])
        if "type mismatch" in reason:
            reason += " (an option's value is of the wrong kind: numbers for numeric options, " \
                      "strings for the others, e.g. 'yes' or 'no' for switches)"
        raise ValueError(f"ipopt_options: {reason} (options {ipopt})") from None
    return _compiled(solver, {k: v for k, v in opts.items() if k != "expand"}) if compile \
        else solver


def _solver(problem: OCP, ipopt: dict, compile: bool = False) -> ca.Function:
    """This thread's IPOPT solver for the structure of ``problem`` and ``ipopt`` (built once)."""
    key = (problem.structure, tuple(sorted((k, repr(v)) for k, v in ipopt.items())), compile)
    cache = _LOCAL.__dict__.setdefault("solvers", {})
    if key not in cache:
        with _BUILD_LOCK:
            cache[key] = _build(problem, dict(ipopt), compile)
    return cache[key]


def solve_dms(problem: OCP, *, initial_guess: OCPResult | ArrayLike | None = None,
              compile: bool = False, **ipopt_options) -> OCPResult:
    """Solve ``problem`` by direct multiple shooting with IPOPT.

    Parameters
    ----------
    problem : OCP
    initial_guess : OCPResult or array (N, nu), optional
        Controls to start from; the states are their rollout.  Default: the
        midpoint of the control box.
    compile : bool
        Compile the NLP's functions to C with gcc instead of running them in CasADi's
        virtual machine: about 1.3x faster solves on the hitting tasks (medians per task
        1.26-1.37x; 0.84-1.76x per start, whose iterations differ by rounding), after
        6-15 s of gcc once per problem structure, cached on
        disk like ILQG's passes (``$MFAL_CACHE``).  Off by default: few studies solve
        enough to repay the first build.  Without gcc, or if gcc fails, a
        ``RuntimeError`` starting ``compile:``.
    **ipopt_options
        Passed to IPOPT (defaults: ``tol=1e-10``, ``max_iter=3000``, silent); an
        option IPOPT refuses is a ``ValueError`` naming ``ipopt_options``.

    Safe to call from several threads at once: each thread has its own solver.

    Returns
    -------
    OCPResult
        ``x`` is the rollout of the optimal ``u``; ``success`` and ``message``
        are IPOPT's.
    """
    check_problem(problem)
    if not isinstance(compile, (bool, np.bool_)):
        raise ValueError(f"compile: expected True or False, got {compile!r}")
    ipopt_options = _check_ipopt_options(ipopt_options)
    solver = _solver(problem, {**_DEFAULT_IPOPT, **ipopt_options}, bool(compile))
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
    if stats.get("return_status") == "Invalid_Option":  # refused only when the solve starts
        raise ValueError(f"ipopt_options: IPOPT refused an option when solving (options "
                         f"{ipopt_options}), e.g. a linear_solver this IPOPT build lacks; "
                         f"IPOPT's own message (print_level >= 1) names it")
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
