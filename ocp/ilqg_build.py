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
(cached on disk, keyed by a hash of the generated code) they are not: the C
code then loops over one node function instead of unrolling the horizon,
which cuts gcc's time 10-15x (MACCEPA: 4 s instead of 45-70 s) at the same
run time.
"""

from __future__ import annotations

import hashlib
import itertools
import os
import shutil
import subprocess
import tempfile
import warnings
from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["ILQGFunctions", "build_ilqg"]

_PD_MIN = 1e-12  # smallest Cholesky pivot accepted as positive definite
# gcc -O1: on the MACCEPA backward pass (1.9 MB of C) 26 s against 40 s for -O2, and the
# same run time (37 us per call both)
_OPTIMISE = "-O1"


@dataclass(frozen=True)
class ILQGFunctions:
    """The compiled passes of one problem structure."""

    backward: ca.Function
    forward: ca.Function
    line_search: ca.Function
    nx: int
    nu: int
    horizon: int


def _chol(A: ca.SX, n: int):
    """Lower Cholesky factor of ``A`` (n x n, SX) and a flag: 1 if positive definite."""
    L = [[ca.SX(0) for _ in range(n)] for _ in range(n)]
    ok = ca.SX(1)
    for j in range(n):
        s = A[j, j] - sum((L[j][p] ** 2 for p in range(j)), ca.SX(0))
        ok = ok * (s > _PD_MIN)
        L[j][j] = ca.sqrt(ca.if_else(s > _PD_MIN, s, 1.0))  # safe value when it fails
        for i in range(j + 1, n):
            r = A[i, j] - sum((L[i][p] * L[j][p] for p in range(j)), ca.SX(0))
            L[i][j] = r / L[j][j]
    return L, ok


def _chol_solve(L, B: ca.SX, n: int) -> ca.SX:
    """Solve ``L L^T X = B`` by forward and back substitution (unrolled)."""
    y = [None] * n
    for i in range(n):
        y[i] = (B[i, :] - sum((L[i][p] * y[p] for p in range(i)), ca.SX.zeros(1, B.shape[1])))
        y[i] = y[i] / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum((L[p][i] * x[p] for p in range(i + 1, n)),
                           ca.SX.zeros(1, B.shape[1]))) / L[i][i]
    return ca.vertcat(*x)


def _clamp(v, lower, upper, bounded):
    """Clamp entries of ``v`` whose control is bounded; leave the others untouched."""
    return ca.vertcat(*[ca.fmin(ca.fmax(v[i], lower[i]), upper[i]) if bounded[i] else v[i]
                        for i in range(v.numel())])


def _masked_solve(H, rhs, free, nu):
    """Solve on the free set: ``(D H D + I - D) X = D rhs`` with ``D = diag(free)``."""
    D = ca.diag(free)
    L, _ = _chol(ca.mtimes([D, H, D]) + ca.diag(1 - free), nu)
    return _chol_solve(L, ca.mtimes(D, rhs), nu)


def _box_qp_enumerate(H, g, lower, upper, sides):
    """Exact box-QP for few bounded controls: try every active set, keep the best feasible.

    Each bounded control is free, at its lower or at its upper bound (3^n_b sets);
    the minimiser of the strictly convex QP is the best feasible stationary point
    of these.  Returns the minimiser and the free mask at it.
    """
    nu = g.numel()
    choices = [(0,) + ((1,) if lo else ()) + ((2,) if hi else ()) for lo, hi in sides]
    best = best_v = best_free = None
    for combo in itertools.product(*choices):
        free = ca.DM([1.0 if c == 0 else 0.0 for c in combo])
        fixed = ca.vertcat(*[0 if c == 0 else (lower[i] if c == 1 else upper[i])
                             for i, c in enumerate(combo)])
        d = fixed - _masked_solve(H, g + ca.mtimes(H, fixed), free, nu)
        feasible = ca.SX(1)
        for i, c in enumerate(combo):
            if c == 0 and any(sides[i]):
                feasible = feasible * (d[i] >= lower[i]) * (d[i] <= upper[i])
                d[i] = ca.fmin(ca.fmax(d[i], lower[i]), upper[i])  # rounding at the bound
        v = ca.dot(g, d) + 0.5 * ca.bilin(H, d, d)
        if best is None:
            best, best_v, best_free = d, ca.if_else(feasible, v, np.inf), ca.SX(free)
            continue
        better = ca.logic_and(feasible, v < best_v)
        best = ca.if_else(better, d, best)
        best_free = ca.if_else(better, free, best_free)
        best_v = ca.if_else(better, v, best_v)
    return best, best_free


def _box_qp_projected_newton(H, g, lower, upper, start, bounded, iterations, ls_steps):
    """Projected-Newton box-QP (Tassa et al. 2014, Alg. 1), unrolled, for many controls."""
    nu = g.numel()

    def clamped_mask(d):
        grad = g + ca.mtimes(H, d)
        return ca.vertcat(*[ca.logic_or(ca.logic_and(d[i] <= lower[i], grad[i] > 0),
                                        ca.logic_and(d[i] >= upper[i], grad[i] < 0))
                            if bounded[i] else ca.SX(0) for i in range(nu)]), grad

    def value(d):
        return ca.dot(g, d) + 0.5 * ca.bilin(H, d, d)

    d = _clamp(start, lower, upper, bounded)
    for _ in range(iterations):
        clamped, grad = clamped_mask(d)
        search = -_masked_solve(H, grad, 1 - clamped, nu)  # Newton step on the free set
        sdotg, v0, new = ca.dot(search, grad), value(d), d
        for j in reversed(range(ls_steps)):  # first accepted step wins: build from the end
            cand = _clamp(d + 0.5 ** j * search, lower, upper, bounded)
            armijo = (value(cand) - v0) <= 0.1 * ca.dot(grad, cand - d)
            new = ca.if_else(ca.logic_and(armijo, sdotg < 0), cand, new)
        d = new
    clamped, _ = clamped_mask(d)
    return d, 1 - clamped


def _box_qp(H, g, Qux, lower, upper, start, sides, iterations, ls_steps):
    """Box-QP ``min 0.5 d'Hd + g'd, lower <= d <= upper`` of one node (Tassa et al. 2014).

    Exact enumeration of active sets for up to 4 bounded controls, projected
    Newton beyond.  Returns the minimiser ``k``, the gains ``K`` (rows of clamped
    controls zero) and the positive-definiteness flag of ``H``.
    """
    nu = g.numel()
    _, ok = _chol(H, nu)
    bounded = [lo or hi for lo, hi in sides]
    if sum(bounded) <= 4:
        d, free = _box_qp_enumerate(H, g, lower, upper, sides)
    else:
        d, free = _box_qp_projected_newton(H, g, lower, upper, start, bounded, iterations,
                                           ls_steps)
    return d, -_masked_solve(H, Qux, free, nu), ok


def _node_derivatives(step, rhs, basis, dt, hessian, second_order, x, u, w_run, Vx):
    """Cost gradient/Hessian and dynamics Jacobians at one node (SX)."""
    nx, nu = x.numel(), u.numel()
    _, lf = basis.functions(nx, nu)
    z = ca.vertcat(x, u)
    F = step(x, u)
    fz = ca.jacobian(F, z)
    xd = (F - x) / dt
    c = dt * ca.dot(w_run, lf(x, u, xd)) if basis.n_running else ca.SX(0)
    cz = ca.gradient(c, z)
    if hessian == "exact":
        czz = ca.hessian(c, z)[0]
    else:  # Gauss-Newton: curvature of the features, not of the dynamics inside xd
        y = ca.SX.sym("y", 2 * nx + nu)
        cy = dt * ca.dot(w_run, lf(y[:nx], y[nx:nx + nu], y[nx + nu:])) if basis.n_running \
            else ca.SX(0)
        Hy = ca.substitute(ca.hessian(cy, y)[0], y, ca.vertcat(x, u, xd))
        J = ca.vertcat(ca.SX.eye(nx + nu), (fz - ca.horzcat(ca.SX.eye(nx), ca.SX(nx, nu))) / dt)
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
    Vxx_s = 0.5 * (Vxx + Vxx.T)
    _, cz, czz, fz = _node_derivatives(problem.step, plant.dynamics, basis, dt, opts["hessian"],
                                       opts["second_order"], x, u, w_run, Vx)
    fx, fu = fz[:, :nx], fz[:, nx:]
    Qx = cz[:nx] + ca.mtimes(fx.T, Vx)
    Qu = cz[nx:] + ca.mtimes(fu.T, Vx)
    Qxx = czz[:nx, :nx] + ca.mtimes([fx.T, Vxx_s, fx])
    Quu = czz[nx:, nx:] + ca.mtimes([fu.T, Vxx_s, fu])
    Qux = czz[nx:, :nx] + ca.mtimes([fu.T, Vxx_s, fx])
    Quu = 0.5 * (Quu + Quu.T)
    H = Quu + mu * ca.SX.eye(nu)  # Levenberg-Marquardt on the control Hessian
    if opts["node_shift"]:
        # where Q_uu + mu I is not positive definite, shift that node alone by a Gershgorin
        # bound (then it is), instead of failing the whole pass and raising mu everywhere
        _, pd = _chol(H, nu)
        radius = [H[i, i] - sum(ca.fabs(H[i, j]) for j in range(nu) if j != i)
                  for i in range(nu)]
        scale = 1.0 + sum(ca.fabs(H[i, i]) for i in range(nu))
        shift = ca.fmax(0.0, 1e-6 * scale - ca.mmin(ca.vertcat(*radius)))
        H = ca.if_else(pd, H, H + shift * ca.SX.eye(nu))
    if any(lo or hi for lo, hi in sides):
        k, K, ok = _box_qp(H, Qu, Qux, ca.DM(lo) - u, ca.DM(hi) - u, k_prev, sides,
                           opts["box_iterations"], opts["box_line_search"])
    else:
        L, ok = _chol(H, nu)
        sol = -_chol_solve(L, ca.horzcat(Qu, Qux), nu)
        k, K = sol[:, 0], sol[:, 1:]
    Vx_new = Qx + ca.mtimes([K.T, Quu, k]) + ca.mtimes(K.T, Qu) + ca.mtimes(Qux.T, k)
    Vxx_new = Qxx + ca.mtimes([K.T, Quu, K]) + ca.mtimes(K.T, Qux) + ca.mtimes(Qux.T, K)
    dV = ca.vertcat(ca.dot(k, Qu), 0.5 * ca.bilin(Quu, k, k))
    return ca.Function("ilqg_backward_node", [Vx, Vxx, x, u, k_prev, w, mu],
                       [Vx_new, 0.5 * (Vxx_new + Vxx_new.T), K, k, dV, 1 - ok])


def _build_backward(problem, opts) -> ca.Function:
    basis, N = problem.basis, problem.horizon
    nx, nu = problem.plant.nx, problem.plant.nu
    hf, _ = basis.functions(nx, nu)
    xs, ws = ca.SX.sym("xN", nx), ca.SX.sym("w", basis.size)
    h = ca.dot(ws[:basis.n_terminal], hf(xs)) if basis.n_terminal else ca.SX(0)
    terminal = ca.Function("ilqg_terminal", [xs, ws], [ca.gradient(h, xs), ca.hessian(h, xs)[0]])
    node = _backward_node(problem, opts).mapaccum("ilqg_backward_sweep", N, 2, {})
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
    u = _clamp(ub + alpha * kt + ca.mtimes(Kt, x - xb), ca.DM(lo), ca.DM(hi), bounded)
    x_next = problem.step(x, u)
    node = ca.Function("ilqg_forward_node", [x, xb, ub, Kt, kt, alpha],
                       [x_next, u, lf(x, u, (x_next - x) / dt)]).mapaccum("ilqg_rollout", N)
    x0, Xb, Ub = ca.MX.sym("x0", nx), ca.MX.sym("X_bar", nx, N + 1), ca.MX.sym("U_bar", nu, N)
    K, k = ca.MX.sym("K", nu, nx * N), ca.MX.sym("k", nu, N)
    a, w = ca.MX.sym("alpha"), ca.MX.sym("w", basis.size)
    Xs, Us, run = node(x0, Xb[:, :N], Ub, K, k, ca.repmat(a, 1, N))
    X = ca.horzcat(x0, Xs)
    xi = ca.vertcat(hf(X[:, N]), ca.sum2(run) * dt)
    fn = ca.Function("ilqg_forward", [x0, Xb, Ub, K, k, a, w], [X, Us, xi, ca.dot(w, xi)],
                     ["x0", "X_bar", "U_bar", "K", "k", "alpha", "w"], ["X", "U", "xi", "cost"])
    return _flatten(fn, opts)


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


def _compile(fn: ca.Function, cache_dir: str) -> ca.Function:
    """Compile ``fn`` to a shared library with gcc, cached on disk by a hash of its C code."""
    os.makedirs(cache_dir, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
        cg.add(fn)
        with open(cg.generate(tmp + os.sep)) as fh:
            code = fh.read()
    digest = hashlib.sha256(code.encode()).hexdigest()[:16]
    lib = os.path.join(cache_dir, f"{fn.name()}_{digest}.so")
    if not os.path.exists(lib):
        c_file = lib[:-3] + ".c"
        with open(c_file, "w") as fh:
            fh.write(code)
        tmp_lib = f"{lib}.{os.getpid()}.tmp"
        subprocess.run(["gcc", _OPTIMISE, "-fPIC", "-shared", c_file, "-o", tmp_lib, "-lm"],
                       check=True, capture_output=True)
        os.replace(tmp_lib, lib)  # atomic: concurrent processes never see half a library
    return ca.external(fn.name(), lib)


def default_cache_dir() -> str:
    """Where compiled libraries go: ``$MFAL_CACHE`` or ``~/.cache/mfal/ilqg``."""
    return os.environ.get("MFAL_CACHE", os.path.join(os.path.expanduser("~"), ".cache",
                                                     "mfal", "ilqg"))


_CACHE: dict = {}


def build_ilqg(problem, *, hessian: str = "gauss-newton", second_order: bool | str = False,
               box_iterations: int = 4, box_line_search: int = 6, expand: bool | None = None,
               compile: bool | None = None, cache_dir: str | None = None,
               n_alphas: int = 8, node_shift: bool = True) -> ILQGFunctions:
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
        per-node box-QP (only for bounded controls).
    expand : bool, optional
        Flatten the passes to SX: faster in the SX virtual machine.  Default:
        True unless ``compile`` (the C code of the unflattened passes loops
        over the nodes, compiles 10-15x faster and runs as fast).
    compile : bool, optional
        Compile the passes to C with gcc, cached on disk in ``cache_dir``.
        Default: when ``gcc`` is on the PATH (a cold build then takes 1.2-2.4 s
        against 0.2-2.7 s for the flattened SX graph, a cached one 0.04-0.11 s,
        and solves run 3-6x faster); if that automatic compile fails, the SX
        passes are used with a warning.
    n_alphas : int
        Number of step lengths the line-search function rolls out at once.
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
    automatic = compile is None
    compile = shutil.which("gcc") is not None if automatic else bool(compile)
    opts = {"hessian": hessian, "second_order": second_order,
            "box_iterations": int(box_iterations), "box_line_search": int(box_line_search),
            "expand": (not compile) if expand is None else bool(expand),
            "node_shift": bool(node_shift)}
    key = (problem.structure, tuple(sorted(opts.items())), compile, int(n_alphas), cache_dir)
    if key not in _CACHE:
        fns = [_build_backward(problem, opts), _build_forward(problem, opts)]
        fns.append(_build_line_search(fns[1], n_alphas, opts))
        try:
            fns = [_compile(fn, cache_dir or default_cache_dir()) for fn in fns] if compile \
                else fns
        except (OSError, subprocess.CalledProcessError) as error:
            if not automatic:
                raise
            warnings.warn(f"compile: gcc failed ({error}); using the SX virtual machine")
            fns = [_flatten(fn, {"expand": expand is None or expand}) for fn in fns]
        _CACHE[key] = ILQGFunctions(*fns, problem.plant.nx, problem.plant.nu, problem.horizon)
    return _CACHE[key]
