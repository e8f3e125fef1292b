"""Compiled passes of ILQG (Todorov & Li 2005; Tassa, Mansard & Todorov 2014).

Each pass over the horizon is ONE CasADi Function, built once per problem
structure (plant, basis, dt, horizon, integrator) and option set:

* ``backward(X, U, k_prev, w, mu) -> (K, k, status)``: derivatives of the
  dynamics and of the weighted cost at every node (exact first derivatives,
  Gauss-Newton or exact cost Hessians, optional second-order dynamics terms),
  the Riccati recursion (a node whose ``Q_uu + mu I`` is not positive definite
  is shifted alone, by a Gershgorin bound, unless ``node_shift=False``) and, at
  every node, a box-QP for the
  controls (Tassa et al. 2014, Algorithm 1), unrolled for a fixed number of
  iterations so that it compiles.  ``status = (dV1, dV2, n_fail, finite)``: the
  expected-decrease terms, the number of nodes where ``Q_uu + mu I`` is not
  positive definite, and 0 (NaN if any gain is not finite).
* ``forward(x0, X_bar, U_bar, K, k, alpha, w) -> (X, U, xi, cost)``: the true
  nonlinear closed-loop rollout ``u = clamp(u_bar + alpha k + K (x - x_bar))``
  with the trajectory's feature vector ``xi`` and cost ``w . xi``.

Weights, ``x0``, the nominal trajectory and the regularisation ``mu`` are
inputs, so one build serves every weight vector (MWAL never recompiles).
Functions are built with ``mapaccum`` over one node.  For CasADi's SX virtual
machine they are expanded to a flat SX graph; when compiled to C with gcc
(``-O2 -march=native``, reassociating; one library for the three passes, cached on disk,
keyed by a hash of the generated code, the flags and the CPU) the backward
pass is not: its C code then loops over one node function instead of
unrolling the horizon, which cuts gcc's time 10-15x (MACCEPA: 4 s instead of
45-70 s) at some run time (MACCEPA, -O1: 43 against 36 us per pass).  The library
also exports the terminal and node functions, and its own backward sweep
(``ilqg_sweep``, :mod:`ocp.ilqg_native`) calls them on the arrays in place: the same
outputs without the MX wrapper's reversals and copies (1.7 of the wrapper's 8 us on
MACCEPA; solves 1.09-1.11x faster), which both loops use.  The small rollout is
flattened when it has at most ``_FLAT_ROLLOUT_BUDGET`` instructions (25-35 % faster,
1-3 s of gcc).
"""

from __future__ import annotations

import shutil
import subprocess
import threading
import warnings
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .ilqg_boxqp import box_qp, cholesky, cholesky_solve, clamp
from .ilqg_gcc import compile_library as _compile  # a module global: tests patch it
from .ilqg_gcc import default_cache_dir, gcc_failure

__all__ = ["ILQGFunctions", "build_ilqg"]

# largest rollout (SX instructions, nodes x per node) compiled flat: MACCEPA, N = 25 is 7250
_FLAT_ROLLOUT_BUDGET = 12000
# the automatic compile found no gcc: said once per process, not at every problem structure
_NO_GCC_WARNED = threading.Event()


@dataclass(frozen=True)
class ILQGFunctions:
    """The compiled passes of one problem structure."""

    backward: ca.Function
    forward: ca.Function
    line_search: ca.Function | None  # built for the fused loop only (n_alphas > 0)
    nx: int
    nu: int
    horizon: int
    library: str | None = None  # the compiled passes with the C loop (ocp/ilqg_driver.c)


def _node_derivatives(step, rhs, basis, dt, hessian, second_order, x, u, w_run, Vx):
    """Cost gradient/Hessian and dynamics Jacobians at one node (SX)."""
    nx, nu = x.numel(), u.numel()
    _, lf = basis.functions(nx, nu)
    z = ca.vertcat(x, u)
    F = step(x, u)
    fz = ca.jacobian(F, z)
    xd = (F - x) / dt
    c = dt * ca.dot(w_run, lf(x, u, xd)) if basis.n_running else ca.SX(0)
    if hessian == "exact":
        cz = ca.gradient(c, z)
        czz = ca.hessian(c, z)[0]
    else:  # Gauss-Newton: curvature of the features, not of the dynamics inside xd
        y = ca.SX.sym("y", 2 * nx + nu)
        cy = dt * ca.dot(w_run, lf(y[:nx], y[nx:nx + nu], y[nx + nu:])) if basis.n_running \
            else ca.SX(0)
        Hy, gy = ca.hessian(cy, y)
        Hy, gy = ca.substitute([Hy, gy], [y], [ca.vertcat(x, u, xd)])
        J = ca.vertcat(ca.SX.eye(nx + nu), (fz - ca.horzcat(ca.SX.eye(nx), ca.SX(nx, nu))) / dt)
        # the chain rule through fz, not reverse mode through the step again: ~10 % of the
        # backward node's instructions
        cz = ca.mtimes(J.T, gy)
        czz = ca.mtimes([J.T, Hy, J])
    if second_order == "rhs":  # curvature of one Euler step, V_x' F_zz ~ dt V_x' f_zz: cheap
        czz = czz + dt * ca.hessian(ca.dot(Vx, rhs(x, u)), z)[0]
    elif second_order:  # full DDP: the curvature of V_x' . F
        czz = czz + ca.hessian(ca.dot(Vx, F), z)[0]
    return c, cz, czz, fz


def _backward_node(problem, opts) -> ca.Function:
    plant, basis = problem.plant, problem.basis
    nx, nu, dt = plant.nx, plant.nu, problem.dt
    lo, hi = plant.control_bounds
    sides = [(bool(np.isfinite(lo[i])), bool(np.isfinite(hi[i]))) for i in range(nu)]
    Vx, Vxx = ca.SX.sym("Vx", nx), ca.SX.sym("Vxx", nx, nx)
    x, u, k_prev = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("k_prev", nu)
    w, mu = ca.SX.sym("w", basis.size), ca.SX.sym("mu")
    w_run = w[basis.n_terminal:]
    # Vxx is symmetric (mirrored by the node before, a Hessian at T): read its upper
    # triangle, not 0.5 (Vxx + Vxx') (72 instructions; the same where it is symmetric)
    Vxx_s = _mirror(lambda i, j: Vxx[i, j], nx)
    _, cz, czz, fz = _node_derivatives(problem.step, plant.dynamics, basis, dt, opts["hessian"],
                                       opts["second_order"], x, u, w_run, Vx)
    fx, fu = fz[:, :nx], fz[:, nx:]
    Qx = cz[:nx] + ca.mtimes(fx.T, Vx)
    Qu = cz[nx:] + ca.mtimes(fu.T, Vx)
    # F' V F for z = (x, u) at once from V F, upper triangle only (it is symmetric):
    # MACCEPA's node takes 2292 instructions against 2767 for three triple products
    Qzz = czz + _symmetric_product(fz, ca.mtimes(Vxx_s, fz))
    Qxx, Qux = Qzz[:nx, :nx], Qzz[nx:, :nx]
    Quu = Qzz[nx:, nx:]
    Quu = 0.5 * (Quu + Quu.T)
    H = Quu + mu * ca.SX.eye(nu)  # Levenberg-Marquardt on the control Hessian
    delta = mu  # H - Quu = delta I
    if opts["node_shift"]:
        # where Q_uu + mu I is not positive definite, shift that node alone by a Gershgorin
        # bound (then it is), instead of failing the whole pass and raising mu everywhere
        _, pd = cholesky(H, nu)
        radius = [H[i, i] - sum(ca.fabs(H[i, j]) for j in range(nu) if j != i)
                  for i in range(nu)]
        scale = 1.0 + sum(ca.fabs(H[i, i]) for i in range(nu))
        shift = ca.fmax(0.0, 1e-6 * scale - ca.mmin(ca.vertcat(*radius)))
        H = ca.if_else(pd, H, H + shift * ca.SX.eye(nu))
        delta = mu + ca.if_else(pd, 0.0, shift)
    if any(lo or hi for lo, hi in sides):
        k, K, ok = box_qp(H, Qu, Qux, ca.DM(lo) - u, ca.DM(hi) - u, k_prev, sides,
                           opts["box_iterations"], opts["box_line_search"])
    else:
        L, ok = cholesky(H, nu)
        sol = -cholesky_solve(L, ca.horzcat(Qu, Qux), nu)
        k, K = sol[:, 0], sol[:, 1:]
    # Tassa et al.'s value update Qx + K'Quu k + K'Qu + Qux'k (and its Hessian), factored
    Vx_new = Qx + ca.mtimes(K.T, ca.mtimes(Quu, k) + Qu) + ca.mtimes(Qux.T, k)
    # Qxx + K'(Quu K + Qux) + Qux' K, with K = -H_ff^-1 Qux_f on the free controls and 0 on
    # the clamped ones, is Qxx + (Qux - delta K)' K: symmetric, its upper triangle mirrored
    # (MACCEPA's node: 90 instructions fewer)
    QK = Qux - delta * K
    Vxx_new = _mirror(lambda i, j: Qxx[i, j] + ca.dot(QK[:, i], K[:, j]), nx)
    dV = ca.vertcat(ca.dot(k, Qu), 0.5 * ca.bilin(Quu, k, k))
    # dense outputs: the C sweep (ocp/ilqg_driver.c) writes them straight into its arrays
    return ca.Function("ilqg_backward_node", [Vx, Vxx, x, u, k_prev, w, mu],
                       [ca.densify(v) for v in (Vx_new, Vxx_new, K, k, dV, 1 - ok)])


def _mirror(entry, n: int) -> ca.SX:
    """Symmetric n x n SX matrix from ``entry(i, j)`` evaluated for ``i <= j`` only."""
    rows = [[None] * n for _ in range(n)]
    for i in range(n):
        for j in range(i, n):
            rows[i][j] = rows[j][i] = entry(i, j)
    return ca.vertcat(*[ca.horzcat(*r) for r in rows])


def _symmetric_product(F: ca.SX, SF: ca.SX) -> ca.SX:
    """``F' S F`` from ``SF = S F`` for symmetric ``S``: only ``i <= j`` entries computed."""
    return _mirror(lambda i, j: ca.dot(F[:, i], SF[:, j]), F.shape[1])


def _backward_parts(problem, opts) -> tuple[ca.Function, ca.Function]:
    """The terminal value's derivatives ``(x_N, w) -> (Vx, Vxx)`` and the node function,
    both with dense outputs."""
    basis, nx, nu = problem.basis, problem.plant.nx, problem.plant.nu
    hf, _ = basis.functions(nx, nu)
    xs, ws = ca.SX.sym("xN", nx), ca.SX.sym("w", basis.size)
    h = ca.dot(ws[:basis.n_terminal], hf(xs)) if basis.n_terminal else ca.SX(0)
    terminal = ca.Function("ilqg_terminal", [xs, ws], [ca.densify(ca.gradient(h, xs)),
                                                       ca.densify(ca.hessian(h, xs)[0])])
    return terminal, _backward_node(problem, opts)


def _build_backward(problem, opts, parts) -> ca.Function:
    """The MX backward pass over the horizon from ``_backward_parts``' functions."""
    basis, N = problem.basis, problem.horizon
    nx, nu = problem.plant.nx, problem.plant.nu
    terminal, node = parts
    node = node.mapaccum("ilqg_backward_sweep", N, 2, {})
    X, U = ca.MX.sym("X", nx, N + 1), ca.MX.sym("U", nu, N)
    k_prev, w, mu = ca.MX.sym("k_prev", nu, N), ca.MX.sym("w", basis.size), ca.MX.sym("mu")
    rev = list(range(N - 1, -1, -1))
    VxN, VxxN = terminal(X[:, N], w)
    _, _, K, k, dV, fail = node(VxN, VxxN, X[:, rev], U[:, rev], k_prev[:, rev],
                                ca.repmat(w, 1, N), ca.repmat(mu, 1, N))
    K = ca.horzcat(*[K[:, i * nx:(i + 1) * nx] for i in rev])  # back to time order
    finite = ca.sum1(ca.sum2(K - K)) + ca.sum1(ca.sum2(k - k))  # NaN unless all finite
    status = ca.vertcat(ca.sum2(dV), ca.sum2(fail), finite)
    fn = ca.Function("ilqg_backward", [X, U, k_prev, w, mu], [K, k[:, rev], status],
                     ["X", "U", "k_prev", "w", "mu"], ["K", "k", "status"])
    return _flatten(fn, opts)


def _build_forward(problem, opts) -> ca.Function:
    plant, basis, N, dt = problem.plant, problem.basis, problem.horizon, problem.dt
    nx, nu = plant.nx, plant.nu
    lo, hi = plant.control_bounds
    bounded = [bool(np.isfinite(lo[i]) or np.isfinite(hi[i])) for i in range(nu)]
    hf, lf = basis.functions(nx, nu)
    x, xb, ub = ca.SX.sym("x", nx), ca.SX.sym("x_bar", nx), ca.SX.sym("u_bar", nu)
    Kt, kt, alpha = ca.SX.sym("K", nu, nx), ca.SX.sym("k", nu), ca.SX.sym("alpha")
    u = clamp(ub + alpha * kt + ca.mtimes(Kt, x - xb), ca.DM(lo), ca.DM(hi), bounded)
    x_next = problem.step(x, u)
    node_fn = ca.Function("ilqg_forward_node", [x, xb, ub, Kt, kt, alpha],
                          [x_next, u, lf(x, u, (x_next - x) / dt)])
    node = node_fn.mapaccum("ilqg_rollout", N)
    x0, Xb, Ub = ca.MX.sym("x0", nx), ca.MX.sym("X_bar", nx, N + 1), ca.MX.sym("U_bar", nu, N)
    K, k = ca.MX.sym("K", nu, nx * N), ca.MX.sym("k", nu, N)
    a, w = ca.MX.sym("alpha"), ca.MX.sym("w", basis.size)
    Xs, Us, run = node(x0, Xb[:, :N], Ub, K, k, ca.repmat(a, 1, N))
    X = ca.horzcat(x0, Xs)
    xi = ca.vertcat(hf(X[:, N]), ca.sum2(run) * dt)
    fn = ca.Function("ilqg_forward", [x0, Xb, Ub, K, k, a, w], [X, Us, xi, ca.dot(w, xi)],
                     ["x0", "X_bar", "U_bar", "K", "k", "alpha", "w"], ["X", "U", "xi", "cost"])
    # compiled, a flat rollout runs 25-35 % faster than the loop over nodes (MACCEPA: 4.9
    # against 6.5 us, its line search 36 against 46); gcc's time grows with its size
    small = N * node_fn.n_instructions() <= _FLAT_ROLLOUT_BUDGET
    return _flatten(fn, {"expand": opts["expand"] or (opts["compile"] and small)})


def _build_line_search(forward: ca.Function, n_alphas: int, opts) -> ca.Function:
    """Closed-loop rollouts for ``n_alphas`` step lengths in one call.

    Returns all of them (side by side, as ``forward``'s outputs) so that the
    chosen one is copied, not rolled out again.
    """
    args = [ca.MX.sym(forward.name_in(i), forward.sparsity_in(i)) for i in range(forward.n_in())]
    alphas = ca.MX.sym("alphas", 1, n_alphas)
    many = forward.map(n_alphas)
    X, U, xi, costs = many(*args[:5], alphas, args[6])
    fn = ca.Function("ilqg_line_search", args[:5] + [alphas, args[6]], [X, U, xi, costs],
                     ["x0", "X_bar", "U_bar", "K", "k", "alphas", "w"],
                     ["X", "U", "xi", "costs"])
    return _flatten(fn, opts)


def _flatten(fn: ca.Function, opts) -> ca.Function:
    """Expand to one SX graph and merge common subexpressions (``casadi.cse``)."""
    if not opts["expand"]:
        return fn
    fn = fn.expand()
    ins = fn.sx_in()
    return ca.Function(fn.name(), ins, ca.cse(fn.call(ins)), fn.name_in(), fn.name_out())


_CACHE: dict = {}
_BUILD_LOCK = threading.Lock()  # one build at a time: threads of one structure build it once


def build_ilqg(problem, *, hessian: str = "gauss-newton", second_order: bool | str = False,
               box_iterations: int = 4, box_line_search: int = 6, expand: bool | None = None,
               compile: bool | None = None, cache_dir: str | None = None,
               n_alphas: int = 0, node_shift: bool = True) -> ILQGFunctions:
    """Build (or fetch from the in-process cache) the compiled ILQG passes of ``problem``.

    Parameters
    ----------
    problem : OCP
    hessian : {"gauss-newton", "exact"}
        Cost Hessian: of the features with the dynamics inside ``xdot``
        linearised (Gauss-Newton), or the exact Hessian of the step cost.
    second_order : bool or "rhs"
        Add the dynamics curvature ``V_x' F_zz`` (full DDP); ``"rhs"`` uses the
        cheaper one-Euler-step estimate ``dt V_x' f_zz`` of the continuous
        right-hand side.
    box_iterations, box_line_search : int
        Unrolled projected-Newton iterations and line-search halvings of the
        per-node box-QP, used only with more than 4 bounded controls (fewer are
        solved exactly).  The defaults (4, 6) are near-optimal from ILQG's warm
        start; from a cold start a node can stall where the Newton step needs a
        step below 2^-5 (3 of 300 random 5-control QPs; 30 and 20 solve all 300).
    expand : bool, optional
        Flatten the passes to SX: faster in the SX virtual machine.  Default:
        True unless ``compile`` (the C code of the unflattened backward pass
        loops over the nodes and compiles 10-15x faster; a small rollout is
        flattened for C too).
    compile : bool, optional
        Compile the passes to C with gcc, cached on disk in ``cache_dir``.
        Default: when ``gcc`` is on the PATH (a cold build then takes 1.2-2.2 s
        against 0.2-1.0 s for the flattened SX graph, a cached one 0.03-0.10 s,
        and solves run 10-11x faster on the hitting tasks, 5x on LQR;
        ``benchmarks/results/ilqg.md`` (a), (b), (f)), else the SX passes with a warning
        (once per process); if that automatic compile fails, the SX
        passes are used with a warning (and kept for later automatic builds, but
        never for ``compile=True``, which raises ``RuntimeError`` with gcc's message).
    n_alphas : int
        Number of step lengths the line-search function rolls out at once; 0
        builds none (the buffered loop rolls out one step length at a time).
    node_shift : bool
        Where ``Q_uu + mu I`` is not positive definite, add a Gershgorin shift
        at that node only (no failed backward passes).
    """
    if hessian not in ("gauss-newton", "exact"):
        raise ValueError(f"hessian: expected 'gauss-newton' or 'exact', got {hessian!r}")
    for name, v in (("box_iterations", box_iterations), ("box_line_search", box_line_search)):
        if int(v) != v or v < 1:
            raise ValueError(f"{name}: must be a positive integer, got {v}")
    if second_order not in (False, True, "rhs"):
        raise ValueError(f"second_order: expected False, True or 'rhs', got {second_order!r}")
    for name, v in (("compile", compile), ("expand", expand), ("node_shift", node_shift)):
        if not (isinstance(v, (bool, np.bool_)) or (v is None and name != "node_shift")):
            raise ValueError(f"{name}: expected True or False, got {v!r}")
    automatic = compile is None
    compile = shutil.which("gcc") is not None if automatic else bool(compile)
    if automatic and not compile and not _NO_GCC_WARNED.is_set():
        _NO_GCC_WARNED.set()
        warnings.warn("compile: gcc is not on the PATH; ILQG runs its passes in CasADi's SX "
                      "virtual machine (5-11x slower solves); install gcc, or pass "
                      "compile=False to choose the virtual machine", stacklevel=3)
    opts = {"hessian": hessian, "second_order": second_order,
            "box_iterations": int(box_iterations), "box_line_search": int(box_line_search),
            "expand": (not compile) if expand is None else bool(expand),
            "node_shift": bool(node_shift), "compile": compile}
    key = (problem.structure, tuple(sorted(opts.items())), compile, int(n_alphas), cache_dir)
    # the SX passes an automatic compile fell back to: never what compile=True asked for
    fallback = (*key, "gcc failed")
    lookup = (fallback, key) if automatic else (key,)
    found = next((_CACHE[k] for k in lookup if k in _CACHE), None)
    if found is None:
        with _BUILD_LOCK:  # re-checked: another thread may have built it meanwhile
            found = next((_CACHE[k] for k in lookup if k in _CACHE), None)
            if found is None:
                found = _build_into_cache(problem, opts, key, fallback, automatic, expand,
                                          cache_dir, int(n_alphas))
    return found


def _build_into_cache(problem, opts, key, fallback, automatic, expand, cache_dir, n_alphas):
    """Build the passes of :func:`build_ilqg`, store them under ``key`` (or ``fallback``
    when an automatic compile failed) and return them."""
    parts = _backward_parts(problem, opts)
    fns = [_build_backward(problem, opts, parts), _build_forward(problem, opts)]
    if n_alphas:
        fns.append(_build_line_search(fns[1], n_alphas, opts))
    library = None
    try:
        if opts["compile"]:
            # the terminal and node functions are exported too: the library's own backward
            # sweep (ilqg_sweep, ocp/ilqg_driver.c) calls them in place
            compiled, library = _compile(fns + list(parts), cache_dir or default_cache_dir())
            fns = compiled[:len(fns)]
    except (OSError, subprocess.CalledProcessError) as error:
        if not automatic:
            raise RuntimeError(f"compile: gcc failed ({gcc_failure(error)})") from error
        warnings.warn(f"compile: gcc failed ({gcc_failure(error)}); using the SX virtual "
                      f"machine")
        fns = [_flatten(fn, {"expand": expand is None or expand}) for fn in fns]
        key = fallback
    backward, forward, *line_search = fns
    _CACHE[key] = ILQGFunctions(backward, forward, line_search[0] if line_search else None,
                                problem.plant.nx, problem.plant.nu, problem.horizon, library)
    return _CACHE[key]
