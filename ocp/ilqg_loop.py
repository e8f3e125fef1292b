"""The ILQG iteration loop (Todorov & Li 2005) on numpy buffers bound to the compiled passes.

Each compiled pass of :mod:`ocp.ilqg_build` is evaluated through a CasADi
``FunctionBuffer``: its inputs and outputs are numpy arrays bound once, so a
call adds 0.2-0.3 us to the compiled code instead of the 20 us of
``Function.call`` plus 30-70 us per numpy <-> ``DM`` conversion.  The loop body
(line search, Levenberg-Marquardt schedule, stopping test) is the one documented
in :mod:`ocp.ilqg`; :mod:`ocp.ilqg_native` runs the same loop in C.
"""

from __future__ import annotations

import math
import threading

import numpy as np

__all__ = ["MESSAGES", "Workspace", "outcome", "workspace", "run_loop"]


def _bind(fn, inputs: list, outputs: list, keep: list):
    """``fn``'s evaluation with numpy arrays bound to all its inputs and outputs.

    Returns the buffer's bare evaluate callable (no Python wrapper per call);
    the buffer and the arrays, whose raw pointers it holds, go into ``keep``.
    """
    _check_sizes(fn, inputs, outputs)
    buffer, evaluate = fn.buffer()
    keep.extend([buffer, evaluate, *inputs, *outputs])
    for i, a in enumerate(inputs):
        buffer.set_arg(i, a)
    for i, a in enumerate(outputs):
        buffer.set_res(i, a)
    return evaluate


def _check_sizes(fn, inputs: list, outputs: list) -> None:
    """The arrays bound to ``fn`` (or to code standing for it) are contiguous and its size."""
    for i, a in enumerate(inputs):
        assert a.size == fn.nnz_in(i) and a.flags.c_contiguous
    for i, a in enumerate(outputs):
        assert a.size == fn.nnz_out(i) and a.flags.c_contiguous


class Workspace:
    """Preallocated arrays (flat, column-major like CasADi) and the bound passes.

    ``X, U, xi, cost`` hold the nominal trajectory, ``Xc, Uc, xic, costc`` and
    ``Xa, Ua, xia, costa`` two candidate rollouts (of ``forward`` and
    ``forward_alt``); ``K, k`` the gains of the last backward pass.
    """

    def __init__(self, fns, nw: int):
        N, nx, nu = fns.horizon, fns.nx, fns.nu
        self.N, self.nx, self.nu, self.nw = N, nx, nu, nw
        z = np.zeros
        self.x0, self.w, self.mu, self.alpha = z(nx), z(nw), z(1), z(1)
        self.X, self.U, self.xi, self.cost = z(nx * (N + 1)), z(nu * N), z(nw), z(1)
        self.Xc, self.Uc, self.xic, self.costc = z(nx * (N + 1)), z(nu * N), z(nw), z(1)
        # a second candidate slot for the scanning line search: the best candidate so far
        # stays in one slot while the next step length is rolled out into the other
        self.Xa, self.Ua, self.xia, self.costa = z(nx * (N + 1)), z(nu * N), z(nw), z(1)
        self.K, self.k, self.k_prev, self.status = z(nu * nx * N), z(nu * N), z(nu * N), z(4)
        self._keep: list = []
        inputs = [self.x0, self.X, self.U, self.K, self.k, self.alpha, self.w]
        self.forward = _bind(fns.forward, inputs, [self.Xc, self.Uc, self.xic, self.costc],
                             self._keep)
        self.forward_alt = _bind(fns.forward, inputs, [self.Xa, self.Ua, self.xia, self.costa],
                                 self._keep)
        self.slots = ((self.forward, self.costc), (self.forward_alt, self.costa))
        arrays = [self.X, self.U, self.k_prev, self.w, self.mu, self.K, self.k, self.status]
        if getattr(fns, "library", None):  # compiled: the library's in-place sweep, as the C loop
            from .ilqg_native import bound_sweep

            _check_sizes(fns.backward, arrays[:5], arrays[5:])  # the pass it stands for
            self.backward = bound_sweep(fns.library, arrays, self._keep)
        else:
            self.backward = _bind(fns.backward, arrays[:5], arrays[5:], self._keep)

    # slice assignment, not np.copyto: 0.6 against 2 us per call, 4 calls per iteration
    def accept(self, slot: int = 0):
        """Candidate slot 0 (``forward``) or 1 (``forward_alt``) becomes the nominal."""
        X, U, xi, cost = ((self.Xc, self.Uc, self.xic, self.costc) if slot == 0
                          else (self.Xa, self.Ua, self.xia, self.costa))
        self.X[:] = X
        self.U[:] = U
        self.xi[:] = xi
        self.cost[0] = cost[0]

    def rollout(self, X_bar, U_bar, K_flat, alpha=0.0):
        """Closed-loop rollout from ``x0`` about (X_bar, U_bar) with gains K; made nominal."""
        self.X[:] = X_bar
        self.U[:] = U_bar
        self.K[:] = K_flat
        self.k[:] = 0.0
        self.alpha[0] = alpha
        self.forward()
        self.accept()


_LOCAL = threading.local()  # a FunctionBuffer is not re-entrant: one workspace per thread


def workspace(fns, nw: int) -> Workspace:
    """The workspace of ``fns`` for the calling thread (built once)."""
    cache = _LOCAL.__dict__.setdefault("workspaces", {})
    key = (id(fns), nw)
    if key not in cache:
        cache[key] = (fns, Workspace(fns, nw))  # holding fns pins its id
    return cache[key][1]


# how a solve ends, by the status codes of both loops (ocp/ilqg_driver.c returns the code)
CONVERGED, MAX_ITERATIONS, NON_FINITE, MU_MAX_PD, MU_MAX_SEARCH = 1, 2, 3, 4, 5
EVAL_FAILED, NO_MEMORY = 6, 7  # the C loop only
MESSAGES = {
    CONVERGED: "converged: expected decrease below tol",
    MAX_ITERATIONS: "maximum iterations reached",
    NON_FINITE: "non-finite derivatives or gains (NaN/inf) about the nominal trajectory",
    MU_MAX_PD: "regularisation exceeded mu_max={mu_max:g}: Q_uu not positive definite",
    MU_MAX_SEARCH: "line search failed and regularisation exceeded mu_max={mu_max:g}",
    EVAL_FAILED: "evaluation of a compiled pass failed",
    NO_MEMORY: "out of memory in the compiled ILQG loop",
}


def outcome(code: int, mu_max: float) -> tuple[bool, str]:
    """``(success, message)`` of a solve that ended with status ``code``."""
    message = MESSAGES.get(code, f"compiled ILQG loop: unknown status {code}")
    return code == CONVERGED, message.format(mu_max=mu_max)


def run_loop(ws: Workspace, opt: dict, alphas: np.ndarray):
    """ILQG iterations from the nominal trajectory in ``ws``.

    Returns ``(log, iterations, success, message)``; the final
    trajectory is left in ``ws.X, ws.U, ws.xi, ws.cost`` and the gains of the
    last backward pass in ``ws.K, ws.k``.
    """
    log: list[dict] = []
    mu, delta, f = float(opt["mu_init"]), 1.0, float(opt["mu_factor"])
    mu_min, mu_max, tol = opt["mu_min"], opt["mu_max"], opt["tol"]
    full_ratio, ratio, max_it = opt["full_step_ratio"], opt["accept_ratio"], opt["max_iterations"]
    pick_best, power = opt["pick"] == "best", opt["mu_power"]
    # the full step alone first; the line search tries the others (all if there are none)
    a_full = float(alphas[0])
    searched = alphas[1:] if alphas.size > 1 else alphas
    alpha_list = [float(a) for a in searched]
    ws.k_prev[:] = 0.0
    cost = float(ws.cost[0])
    it, status, slots = 0, ws.status, ws.slots
    while True:
        ws.mu[0] = mu
        ws.backward()
        dV1, dV2, n_fail, finite = status.tolist()  # Python floats: cheap scalar arithmetic
        if not math.isfinite(finite + dV1 + dV2):
            return (log, it, *outcome(NON_FINITE, mu_max))
        if n_fail:
            delta = max(delta * f, f)
            mu = max(mu * delta, mu_min)
            log.append({"iteration": it, "cost": cost, "expected": np.nan, "actual": np.nan,
                        "mu": mu, "alpha": 0.0, "accepted": False,
                        "note": f"Q_uu not PD at {int(n_fail)} nodes"})
            if mu > mu_max:
                return (log, it, *outcome(MU_MAX_PD, mu_max))
            continue
        if -(dV1 + dV2) < tol * max(1.0, abs(cost)):
            # The step is computed already: take it unless it raises the cost.  On an
            # LQ problem it is exact, and a warm start near the optimum would otherwise
            # stop |du| ~ sqrt(tol) short of it (MWAL's weight error 1e-5 on LQR).
            if -(dV1 + dV2) > 0:
                ws.alpha[0] = a_full
                ws.forward()
                if ws.costc.item() <= cost:
                    ws.accept()
                    ws.k_prev[:] = ws.k
            return (log, it, *outcome(CONVERGED, mu_max))
        if it >= max_it:
            return (log, it, *outcome(MAX_ITERATIONS, mu_max))
        it += 1
        alpha = a_full  # the full step first: accepted outright if its ratio is good
        ws.alpha[0] = alpha
        ws.forward()
        cn = ws.costc.item()
        # alpha * alpha, not alpha**2: pow misrounds some squares (the C loop multiplies)
        expected, actual = -(alpha * dV1 + alpha * alpha * dV2), cost - cn
        accepted = math.isfinite(cn) and expected > 0 and actual >= full_ratio * expected
        slot = 0  # the candidate slot of the accepted rollout
        if not accepted:
            # scan the shorter steps, longest first, and stop once the decrease falls below
            # the best acceptable one: the grid's best step, but 3-4 rollouts, not 7 (the
            # decrease was unimodal along the grid in all 717 searches of the hitting bench)
            choice, best = None, -math.inf
            if math.isfinite(cn) and expected > 0 and actual >= ratio * expected:
                choice, best = (0, alpha, expected, actual, cn), actual  # the full step's
            free = 1  # the slot not holding the best candidate
            for a in alpha_list:
                ws.alpha[0] = a
                run, out = slots[free]
                run()
                c = out[0].item()
                e, d = -(a * dV1 + a * a * dV2), cost - c
                if not d > best:  # strict '>': the first of equal decreases
                    if choice is not None:
                        break
                    continue
                if math.isfinite(c) and e > 0 and d >= ratio * e:
                    choice, best, free = (free, a, e, d, c), d, 1 - free
                    if not pick_best:
                        break
            accepted = choice is not None
            if not accepted:
                choice = (free, a, e, d, c)
            slot, alpha, expected, actual, cn = choice
        log.append({"iteration": it, "cost": cn if accepted else cost, "expected": expected,
                    "actual": actual, "mu": mu, "alpha": alpha, "accepted": accepted})
        if accepted:
            ws.accept(slot)
            cost = cn
            ws.k_prev[:] = ws.k  # warm start of the projected-Newton box-QP
            if alpha >= a_full:
                delta = min(delta / f, 1 / f)
                mu = max(mu * delta, mu_min) if mu > 0 else 0.0
            else:  # a short step: the quadratic model overreaches, shrink the step
                mu = max(mu, mu_min) / alpha**power
        else:
            delta = max(delta * f, f)
            mu = max(mu * delta, mu_min)
            if mu > mu_max:
                return (log, it, *outcome(MU_MAX_SEARCH, mu_max))
