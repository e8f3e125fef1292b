"""Symbolic plants: continuous-time dynamics ``xdot = f(x, u)`` in CasADi SX.

A :class:`Plant` holds a state vector, a control vector, the right-hand side and
a control box.  It discretises itself with CasADi's fixed-step Runge-Kutta
(``casadi.simpleRK``) or an explicit Euler step, and simulates open-loop control
sequences.  Derivatives of everything here come from CasADi.
"""

from __future__ import annotations

import re
from typing import Sequence

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

__all__ = ["INTEGRATORS", "Plant", "check_finite", "check_parameters", "function_name"]

# the step methods of Plant.discretize
INTEGRATORS = ("rk4", "euler")


def check_parameters(plant: str, params: dict, positive: Sequence[str] = (),
                     non_negative: Sequence[str] = ()) -> None:
    """Refuse non-finite parameters, and signs that make no physical sense, by name."""
    bad = [k for k, v in params.items() if not np.isfinite(v)]
    if bad:
        raise ValueError(f"{plant}: non-finite parameter(s) {', '.join(bad)}")
    bad = [f"{k} = {params[k]} (must be > 0)" for k in positive if not params[k] > 0]
    bad += [f"{k} = {params[k]} (must be >= 0)" for k in non_negative if not params[k] >= 0]
    if bad:
        raise ValueError(f"{plant}: physically invalid parameter(s): {'; '.join(bad)}")


def function_name(label: str) -> str:
    """A valid CasADi function name from any label (``"my pend-1"`` -> ``"my_pend_1"``).

    CasADi wants a letter first, then letters, digits and single underscores; the
    label itself stays as given for summaries.
    """
    name = re.sub(r"_+", "_", re.sub(r"[^0-9A-Za-z]", "_", str(label))).strip("_")
    return name if name[:1].isalpha() else f"p_{name}".rstrip("_")


def check_finite(name: str, value: ArrayLike, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """Return ``value`` as a float array, raising ``ValueError`` naming ``name``.

    Checks the shape (when given; ``-1`` matches any size) and that every entry
    is finite.
    """
    arr = np.asarray(value, dtype=float)
    if shape is not None:
        ok = arr.ndim == len(shape) and all(s in (-1, a) for s, a in zip(shape, arr.shape))
        if not ok:
            want = "(" + ", ".join("any" if s == -1 else str(s) for s in shape) \
                + ("," if len(shape) == 1 else "") + ")"
            raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        raise ValueError(f"{name}: contains {bad} non-finite value(s) (NaN or inf)")
    return arr


def _names(given: Sequence[str] | None, sym: ca.SX, field: str,
           option: str | None = None) -> tuple[str, ...]:
    """The given names (one per element of ``sym``), or ``sym``'s own, or ``field0, ...``;
    a wrong count is an error naming ``option`` (default ``field + "_names"``)."""
    if given is None:
        return tuple(sym[i].name() if sym[i].is_symbolic() else f"{field}{i}"
                     for i in range(sym.numel()))
    given = tuple(given)
    if len(given) != sym.numel():
        raise ValueError(f"{option or field + '_names'}: expected {sym.numel()} names, got "
                         f"{len(given)}")
    return given


class Plant:
    """A continuous-time plant ``xdot = rhs(state, control)``.

    Parameters
    ----------
    name : str
        Label used in summaries; CasADi's function names use
        :func:`function_name` of it (``ident``).
    state, control : casadi.SX
        Column vectors of purely symbolic entries.
    rhs : casadi.SX
        Right-hand side, same length as ``state``; a function of ``state`` and
        ``control`` only (no free symbols).
    control_bounds : (lo, hi)
        Box on the controls, each of length ``nu``; entries may be infinite but
        ``lo <= hi`` must hold, with ``lo < inf`` and ``hi > -inf``.
    state_names, control_names : sequence of str, optional
        Defaults to the symbols' names.
    control_units : sequence of str, optional
        One unit per control, for plots (e.g. ``"rad"``, ``"N m"``, ``"-"`` for an
        activation in [0, 1]); default none.
    """

    def __init__(self, name: str, state: ca.SX, control: ca.SX, rhs: ca.SX,
                 control_bounds: tuple[ArrayLike, ArrayLike],
                 state_names: Sequence[str] | None = None,
                 control_names: Sequence[str] | None = None,
                 control_units: Sequence[str] | None = None):
        for field, sym in (("state", state), ("control", control)):
            if not isinstance(sym, ca.SX) or not sym.is_column() or not sym.is_valid_input():
                raise ValueError(f"{field}: must be a column casadi.SX of pure symbols")
        if isinstance(rhs, (list, tuple)):
            rhs = ca.vertcat(*rhs)
        if not isinstance(rhs, ca.SX):
            try:  # a DM, a numpy array (of numbers or of SX entries)
                rhs = ca.SX(rhs)
            except Exception:
                raise ValueError(f"rhs: expected a casadi.SX column (one vertcat), "
                                 f"got {type(rhs).__name__}") from None
        if rhs.shape != state.shape:
            raise ValueError(f"rhs: expected shape {state.shape} (like state), got {rhs.shape}")
        symbols = ca.symvar(ca.vertcat(state, control))
        if len(symbols) != state.numel() + control.numel():
            raise ValueError("state, control: every entry must be a distinct symbol (a symbol "
                             "appears twice, or the control reuses a state)")
        self.name, self.ident = str(name), function_name(name)
        dynamics = ca.Function(f"{self.ident}_rhs", [state, control], [rhs], ["x", "u"],
                               ["xdot"], {"allow_free": True})
        if dynamics.has_free():
            free = ", ".join(str(s) for s in dynamics.free_sx())
            raise ValueError(f"rhs: free symbols not in state or control: {free}")
        self.state, self.control, self.rhs = state, control, rhs
        self.nx, self.nu = state.numel(), control.numel()
        self.state_names = _names(state_names, state, "state")
        self.control_names = _names(control_names, control, "control")
        if control_units is not None and (isinstance(control_units, str) or not all(
                isinstance(v, str) for v in control_units)):
            raise ValueError(f"control_units: expected one string per control, got "
                             f"{control_units!r}")
        self.control_units = (("",) * control.numel() if control_units is None
                              else _names(control_units, control, "control_unit", "control_units"))
        try:
            lo, hi = (np.asarray(b, dtype=float) for b in control_bounds)
        except (TypeError, ValueError):  # None, a number, three items, strings
            raise ValueError(f"control_bounds: expected a pair (lo, hi) of numbers, "
                             f"got {control_bounds!r}") from None
        for side, b in (("lo", lo), ("hi", hi)):
            if b.size not in (1, self.nu) or b.ndim > 1:
                raise ValueError(f"control_bounds: {side} must be a scalar or have length "
                                 f"nu={self.nu}, got shape {b.shape}")
        lo = np.broadcast_to(lo.ravel(), (self.nu,)).copy()
        hi = np.broadcast_to(hi.ravel(), (self.nu,)).copy()
        if np.isnan(lo).any() or np.isnan(hi).any():
            raise ValueError("control_bounds: NaN in bounds")
        if (lo > hi).any():
            i = int(np.argmax(lo > hi))
            raise ValueError(f"control_bounds: lo > hi for control {self.control_names[i]!r} "
                             f"({lo[i]} > {hi[i]})")
        empty = (lo == np.inf) | (hi == -np.inf)  # no finite control lies in the box
        if empty.any():
            i = int(np.argmax(empty))
            raise ValueError(f"control_bounds: control {self.control_names[i]!r} has no finite "
                             f"value in [{lo[i]}, {hi[i]}] (lo = +inf or hi = -inf)")
        self.control_lower, self.control_upper = lo, hi
        self.dynamics = dynamics
        self._discrete: dict = {}

    def __repr__(self) -> str:
        return (f"Plant({self.name!r}, state={list(self.state_names)}, "
                f"control={list(self.control_names)})")

    @property
    def control_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The control box ``(lo, hi)``, each of length ``nu``."""
        return self.control_lower, self.control_upper

    def discretize(self, dt: float, method: str = "rk4", substeps: int = 1) -> ca.Function:
        """Return the SX Function ``(x, u) -> x_next`` for one step of length ``dt``.

        ``method`` is ``"rk4"`` (``casadi.simpleRK``) or ``"euler"``; each step
        is split into ``substeps`` equal sub-steps.  Results are cached.
        """
        dt = float(dt)
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt: must be a positive finite number, got {dt}")
        if method not in INTEGRATORS:
            raise ValueError(f"method (an OCP's integrator): expected 'rk4' or 'euler', "
                             f"got {method!r}")
        try:
            integral = int(substeps) == substeps
        except (TypeError, ValueError, OverflowError):  # None, NaN, inf
            integral = False
        if not integral or substeps < 1:
            raise ValueError(f"substeps: must be a positive integer, got {substeps!r}")
        key = (dt, method, int(substeps))
        if key not in self._discrete:
            x, u = self.state, self.control
            if method == "rk4":
                step = ca.simpleRK(self.dynamics, int(substeps), 4)
                x_next = step(x, u, dt)
            else:
                h, x_next = dt / substeps, x
                for _ in range(int(substeps)):
                    x_next = x_next + h * self.dynamics(x_next, u)
            fn = ca.Function(f"{self.ident}_step", [x, u], [x_next], ["x", "u"], ["x_next"])
            self._discrete[key] = fn.expand() if not fn.is_a("SXFunction") else fn
        return self._discrete[key]

    def simulate(self, x0: ArrayLike, controls: ArrayLike, dt: float, method: str = "rk4",
                 substeps: int = 1) -> np.ndarray:
        """Simulate an open-loop control sequence.

        Parameters
        ----------
        x0 : array (nx,)
        controls : array (N, nu)
        dt : float

        Returns
        -------
        x : array (N + 1, nx)
        """
        x0 = check_finite("x0", x0, (self.nx,))
        controls = check_finite("controls", np.atleast_2d(controls), (-1, self.nu))
        step = self.discretize(dt, method, substeps)
        if controls.shape[0] == 0:  # CasADi refuses a mapaccum of length 0
            return x0[None].copy()
        roll = step.mapaccum(controls.shape[0])
        xs = np.asarray(roll(x0, controls.T)).T
        return np.vstack([x0, xs])
