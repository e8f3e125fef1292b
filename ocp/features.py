"""Cost bases shared by the OCP solvers and by the model-free learner.

A :class:`CostBasis` is a list of named features: terminal ``h(x)`` and running
``l(x, u, xdot)``, written once as CasADi expressions.  ``xdot`` is the mean
rate of a transition, ``(x_next - x) / dt``, so a running feature evaluates to
the same number on a model's discretised step and on a recorded transition.
The trajectory's feature vector (eq. 3) is ``xi = (h_1(x_N), ..., sum_t l_j dt)``.
"""

from __future__ import annotations

from typing import Callable, Mapping

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

__all__ = ["eps_abs", "CostBasis", "hitting_basis", "quadratic_basis"]

_CASADI = (ca.SX, ca.MX, ca.DM)
_eps_abs_numeric: dict[float, ca.Function] = {}


def _eps_abs_expr(x, eps: float):
    a, b, c = -1.0 / (8 * eps**3), 3.0 / (4 * eps), -3.0 * eps / 8
    return ca.if_else(ca.fabs(x) < eps, a * x**4 + b * x**2, ca.fabs(x) + c)


def eps_abs(x: ArrayLike | ca.SX | ca.MX | ca.DM,
            eps: float) -> np.ndarray | float | ca.SX | ca.MX | ca.DM:
    """The epsilon-absolute value of footnote 2, C2-continuous at ``|x| = eps``.

    ``a x^4 + b x^2`` for ``|x| < eps``, else ``|x| + c`` with
    ``a = -1/(8 eps^3)``, ``b = 3/(4 eps)``, ``c = -3 eps/8``.  CasADi input gives
    a CasADi expression (``if_else``); numpy input is evaluated through the same
    expression compiled once per ``eps``.
    """
    eps = float(eps)
    if not (np.isfinite(eps) and eps > 0):
        raise ValueError(f"eps: must be positive and finite, got {eps}")
    if isinstance(x, _CASADI):
        return _eps_abs_expr(x, eps)
    if eps not in _eps_abs_numeric:
        s = ca.SX.sym("x")
        _eps_abs_numeric[eps] = ca.Function("eps_abs", [s], [_eps_abs_expr(s, eps)])
    arr = np.asarray(x, dtype=float)
    if arr.size == 0:  # CasADi refuses a map of length 0
        return arr.copy()
    flat = arr.reshape(1, -1)
    out = np.asarray(_eps_abs_numeric[eps].map(flat.shape[1])(flat)).reshape(arr.shape)
    return out if arr.ndim else float(out)


Terminal = Callable[[ca.SX], ca.SX]
Running = Callable[[ca.SX, ca.SX, ca.SX], ca.SX]


_SIGNATURES = ("a terminal feature is f(x), a running one f(x, u, xdot), and each returns "
               "one scalar CasADi expression")


class CostBasis:
    """Named cost features: terminal ``h(x)`` first, then running ``l(x, u, xdot)``.

    Parameters
    ----------
    terminal : mapping name -> callable(x) -> scalar expression
    running : mapping name -> callable(x, u, xdot) -> scalar expression
    scales : mapping name -> float, optional
        Typical range of each trajectory feature, used by MWAL to normalise
        value differences.  Defaults to 1.
    """

    def __init__(self, terminal: Mapping[str, Terminal] | None = None,
                 running: Mapping[str, Running] | None = None,
                 scales: Mapping[str, float] | None = None, name: str = "basis"):
        self.terminal = dict(terminal or {})
        self.running = dict(running or {})
        self.name = str(name)  # a label: CasADi's function names do not use it
        self.names = tuple(self.terminal) + tuple(self.running)
        if not self.names:
            raise ValueError("CostBasis: needs at least one terminal or running feature")
        if len(set(self.names)) != len(self.names):
            raise ValueError("CostBasis: feature names must be unique across terminal and running")
        scales = dict(scales or {})
        unknown = sorted(set(scales) - set(self.names))
        if unknown:
            raise ValueError(f"scales: unknown feature(s) {', '.join(unknown)}")
        self.scales = np.array([float(scales.get(n, 1.0)) for n in self.names])
        if not np.all(np.isfinite(self.scales) & (self.scales > 0)):
            raise ValueError("scales: every scale must be positive and finite")
        self._fns: dict = {}

    n_terminal = property(lambda self: len(self.terminal))
    n_running = property(lambda self: len(self.running))
    size = property(lambda self: len(self.names))

    def __repr__(self) -> str:
        return (f"CostBasis({self.name!r}, terminal={list(self.terminal)}, "
                f"running={list(self.running)})")

    def check_weights(self, weights: ArrayLike) -> np.ndarray:
        """Validate a weight vector against this basis (length, finiteness)."""
        try:  # a copy: later edits of the caller's array do not reach the problem
            w = np.array(weights, dtype=float).ravel()
            if weights is None:
                raise TypeError
        except (TypeError, ValueError):
            raise ValueError(f"weights: expected {self.size} numbers, got {weights!r}") from None
        if w.size != self.size:
            raise ValueError(f"weights: basis {self.name!r} has {self.size} features "
                             f"{list(self.names)}, got {w.size} weights")
        if not np.all(np.isfinite(w)):
            raise ValueError("weights: contains NaN or inf")
        return w

    def functions(self, nx: int, nu: int) -> tuple[ca.Function, ca.Function]:
        """SX Functions ``h(x) -> (n_terminal,)`` and ``l(x, u, xdot) -> (n_running,)``."""
        key = (int(nx), int(nu))
        if key not in self._fns:
            x, u, xd = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("xdot", nx)
            h = [self._expression(n, f, key, x) for n, f in self.terminal.items()]
            r = [self._expression(n, f, key, x, u, xd) for n, f in self.running.items()]
            hf = ca.Function("basis_terminal", [x], [ca.vertcat(*h) if h else ca.SX(0, 1)],
                             ["x"], ["h"])
            lf = ca.Function("basis_running", [x, u, xd],
                             [ca.vertcat(*r) if r else ca.SX(0, 1)], ["x", "u", "xdot"], ["l"])
            self._fns[key] = (hf, lf)
        return self._fns[key]

    def _expression(self, name: str, f, sizes: tuple, *args) -> ca.SX:
        # One feature on symbols of the plant's sizes; a ValueError naming it if it does
        # not fit them (indexes past nx or nu), is not scalar or has symbols of its own.
        where = f"basis {self.name!r}, feature {name!r}"
        try:
            value = f(*args)
        except (RuntimeError, IndexError) as exc:  # CasADi's slice assertion, numpy's index
            first = str(exc).strip().splitlines()[-1][:200]
            raise ValueError(f"{where}: cannot be built for nx={sizes[0]}, nu={sizes[1]} "
                             f"(does it index a state or control the plant lacks?): "
                             f"{first}") from None
        except Exception as exc:  # wrong arguments, arithmetic CasADi cannot do, ...
            first = str(exc).strip().splitlines()[-1][:200]
            raise ValueError(f"{where}: cannot be built ({type(exc).__name__}: {first}); "
                             f"{_SIGNATURES}") from None
        try:
            e = ca.SX(value)
        except Exception:  # None, a string, a list of expressions
            raise ValueError(f"{where}: returned {type(value).__name__} {value!r:.80}, not one "
                             f"CasADi expression; {_SIGNATURES}") from None
        if e.numel() != 1:
            raise ValueError(f"{where}: must be scalar, got shape {e.shape}")
        free = [str(v) for v in ca.symvar(e)
                if not any(ca.depends_on(a, v) for a in args)]
        if free:
            raise ValueError(f"{where}: depends on symbols that are not its arguments: "
                             f"{', '.join(free)}")
        return e

    def _terminal_function(self, nx: int) -> ca.Function:
        # Terminal features alone: running ones may index controls that a dummy nu lacks.
        key = ("terminal", int(nx))
        if key not in self._fns:
            x = ca.SX.sym("x", nx)
            h = [self._expression(n, f, (nx, "-"), x) for n, f in self.terminal.items()]
            self._fns[key] = ca.Function("basis_terminal", [x],
                                         [ca.vertcat(*h) if h else ca.SX(0, 1)], ["x"], ["h"])
        return self._fns[key]

    def step_function(self, step: ca.Function, dt: float) -> ca.Function:
        """``(x, u) -> l(x, u, (step(x, u) - x) / dt)`` for a discrete model ``step``."""
        x = ca.SX.sym("x", step.size1_in(0))
        u = ca.SX.sym("u", step.size1_in(1))
        _, lf = self.functions(x.numel(), u.numel())
        return ca.Function("running_step", [x, u], [lf(x, u, (step(x, u) - x) / dt)])

    def terminal_values(self, x: ArrayLike) -> np.ndarray:
        """Terminal features at states ``x`` (M, nx) -> (M, n_terminal)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        hf = self._terminal_function(x.shape[1])
        return np.asarray(hf.map(x.shape[0])(x.T)).T.reshape(x.shape[0], self.n_terminal)

    def running_values(self, x: ArrayLike, u: ArrayLike, x_next: ArrayLike,
                       dt: float) -> np.ndarray:
        """Running-feature rates of transitions (M, nx), (M, nu), (M, nx) -> (M, n_running).

        Multiply by ``dt`` for each transition's contribution to ``xi``.
        """
        x, u, x_next = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (x, u, x_next))
        _check_dt(dt)
        if x.ndim != 2 or x_next.shape != x.shape or u.ndim != 2 or u.shape[0] != x.shape[0]:
            raise ValueError(f"transitions: expected x (M, nx), u (M, nu), x_next (M, nx), "
                             f"got {x.shape}, {u.shape}, {x_next.shape}")
        _, lf = self.functions(x.shape[1], u.shape[1])
        xd = (x_next - x) / float(dt)
        out = lf.map(x.shape[0])(x.T, u.T, xd.T)
        return np.asarray(out).T.reshape(x.shape[0], self.n_running)

    def evaluate(self, x: ArrayLike, u: ArrayLike, dt: float) -> np.ndarray:
        """Feature vector ``xi`` of trajectories.

        Parameters
        ----------
        x : array (N + 1, nx) or (K, N + 1, nx)
        u : array (N, nu) or (K, N, nu)
        dt : float

        Returns
        -------
        xi : array (size,) or (K, size)
        """
        x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
        _check_dt(dt)
        single = x.ndim == 2
        if single:
            x, u = x[None], u[None]
        if x.ndim != 3 or u.ndim != 3 or x.shape[0] != u.shape[0] or x.shape[1] != u.shape[1] + 1:
            raise ValueError(f"trajectories: expected x (K, N+1, nx) and u (K, N, nu), "
                             f"got {x.shape} and {u.shape}")
        K, N1, nx = x.shape
        run = self.running_values(x[:, :-1].reshape(-1, nx), u.reshape(K * (N1 - 1), -1),
                                  x[:, 1:].reshape(-1, nx), dt)
        run = run.reshape(K, N1 - 1, self.n_running).sum(axis=1) * dt
        term = self.terminal_values(x[:, -1])
        xi = np.hstack([term, run])
        return xi[0] if single else xi


def _check_dt(dt) -> None:
    if not (np.isscalar(dt) and np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: must be a positive finite number, got {dt!r}")


def hitting_basis(target: float = np.deg2rad(30.0), Z: float = 0.005,
                  eps: float = 0.01) -> CostBasis:
    """The three features of eq. (17), with the effort erratum of notes.md.

    ``accuracy = |q(T) - q*|_eps``, ``velocity = -qdot(T)``, and the running
    ``effort = |Z qddot|_eps``, where ``qddot`` is the mean rate of ``qdot`` over
    the step.  State entries 0 and 1 must be ``q`` and ``qdot`` (true for the
    wrist and MACCEPA), which is what makes the basis transferable.

    Parameters
    ----------
    target : float
        The hitting angle ``q*`` [rad].
    Z : float
        The effort's scale per unit of acceleration [s^2/rad], positive (``|Z qddot|`` is
        even in ``Z``, and at 0 the feature would vanish).
    eps : float
        Half-width of the eps-absolute value's quadratic zone, positive (the same for the
        accuracy [rad] and the scaled acceleration).

    Returns
    -------
    CostBasis
        Terminal ``accuracy``, ``velocity``; running ``effort``; scales 0.5, 30, 1.
    """
    for name, v in (("target", target), ("Z", Z), ("eps", eps)):
        if not np.isfinite(v):
            raise ValueError(f"{name}: must be finite, got {v}")
    if not eps > 0:
        raise ValueError(f"eps: must be positive (the width of the quadratic zone), got {eps}")
    if not Z > 0:  # |Z qddot| is even in Z; at 0 the effort feature is identically zero
        raise ValueError(f"Z: must be positive (the effort's scale per unit of "
                         f"acceleration), got {Z}")
    return CostBasis(
        terminal={"accuracy": lambda x: eps_abs(x[0] - target, eps),
                  "velocity": lambda x: -x[1]},
        running={"effort": lambda x, u, xd: eps_abs(Z * xd[1], eps)},
        scales={"accuracy": 0.5, "velocity": 30.0, "effort": 1.0},
        name="hitting",
    )


def quadratic_basis() -> CostBasis:
    """The two features of eq. (13): ``x(T)^T x(T)`` and ``integral u^T u dt``."""
    return CostBasis(terminal={"state": lambda x: ca.sumsqr(x)},
                     running={"control": lambda x, u, xd: ca.sumsqr(u)},
                     name="quadratic")
