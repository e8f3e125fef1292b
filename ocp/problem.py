"""The optimal-control problem and the result type shared by every solver.

``minimise_u  w . xi(x, u)``  subject to  ``x_{t+1} = F(x_t, u_t)``, ``x_0`` given,
``lo <= u_t <= hi``, where ``F`` is the plant's discretised step and ``xi`` the
cost basis's feature vector (eq. 3/4).
"""

from __future__ import annotations

import dataclasses
import reprlib
from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from models.plant import Plant, check_finite

from .features import CostBasis

__all__ = ["OCP", "OCPResult", "check_problem", "initial_controls"]


@dataclass(frozen=True, eq=False)
class OCP:
    """A finite-horizon OCP: plant, cost basis and weights, start state, grid.

    Parameters
    ----------
    plant : Plant
    basis : CostBasis
    weights : array (basis.size,)
        Follow the basis's feature order: terminal first, then running.  Any finite
        numbers: a negative weight rewards its feature, which can make the problem
        unbounded (``mfal solve`` and MWAL take non-negative weights only).
    x0 : array (nx,)
    dt : float
        Control period [s].
    horizon : int
        Number of control steps ``N``.
    integrator : {"rk4", "euler"}
    substeps : int
        Integrator sub-steps per control step.
    """

    plant: Plant
    basis: CostBasis
    weights: np.ndarray
    x0: np.ndarray
    dt: float
    horizon: int
    integrator: str = "rk4"
    substeps: int = 1

    def __post_init__(self):
        if not isinstance(self.plant, Plant):
            raise TypeError(f"plant: expected a Plant, got {type(self.plant).__name__}")
        if not isinstance(self.basis, CostBasis):
            raise TypeError(f"basis: expected a CostBasis, got {type(self.basis).__name__}")
        set_ = object.__setattr__
        # copies, read-only: the frozen problem does not change with the caller's arrays
        weights = self.basis.check_weights(self.weights)
        x0 = _numbers("x0", self.x0, f"({self.plant.nx},)")
        # a row or column vector is a state; a matrix, or another size, is not (said unravelled)
        if np.squeeze(x0).ndim > 1 or x0.size != self.plant.nx:
            raise ValueError(f"x0: expected shape ({self.plant.nx},), got {x0.shape}")
        x0 = check_finite("x0", x0.ravel(), (self.plant.nx,))
        for name, arr in (("weights", weights), ("x0", x0)):
            arr.flags.writeable = False
            set_(self, name, arr)
        self.basis.functions(self.plant.nx, self.plant.nu)  # the basis fits the plant
        try:
            integral = int(self.horizon) == self.horizon
        except (TypeError, ValueError, OverflowError):  # NaN, inf, a string
            integral = False
        if not integral or self.horizon < 1:
            raise ValueError(f"horizon: must be a positive integer, got {self.horizon!r}")
        set_(self, "horizon", int(self.horizon))
        try:
            set_(self, "dt", float(self.dt))
        except (TypeError, ValueError):
            raise ValueError(f"dt: must be a positive finite number, got {self.dt!r}") from None
        self.step  # validates dt, integrator and substeps

    @property
    def step(self) -> ca.Function:
        """The discrete dynamics ``(x, u) -> x_next``."""
        return self.plant.discretize(self.dt, self.integrator, self.substeps)

    @property
    def structure(self) -> tuple:
        """What a compiled solver depends on; weights and ``x0`` are inputs.

        Holds the plant and basis themselves (hashed by identity), not their
        ``id``: a cache keyed on ``id`` could hand a freed plant's solver to a
        new plant allocated at the same address.
        """
        return (self.plant, self.basis, self.dt, self.horizon,
                self.integrator, self.substeps)

    def replace(self, **changes) -> "OCP":
        """A copy with fields changed, e.g. ``problem.replace(weights=w)``."""
        return dataclasses.replace(self, **changes)

    def rollout(self, u: ArrayLike) -> np.ndarray:
        """States (N + 1, nx) under the open-loop controls ``u`` (N, nu)."""
        u = check_finite("u", u, (self.horizon, self.plant.nu))
        return self.plant.simulate(self.x0, u, self.dt, self.integrator, self.substeps)

    def evaluate(self, u: ArrayLike) -> tuple[np.ndarray, float, np.ndarray]:
        """Roll out ``u`` and return ``(x, cost, features)``."""
        x = self.rollout(u)
        xi = self.basis.evaluate(x, u, self.dt)
        return x, float(self.weights @ xi), xi


@dataclass
class OCPResult:
    """Solution of an :class:`OCP`, in the spirit of ``scipy.optimize.OptimizeResult``.

    Attributes
    ----------
    x : array (N + 1, nx)
        States, the rollout of ``u`` through the discrete dynamics.
    u : array (N, nu)
    cost : float
        ``weights . features``.
    features : array (basis.size,)
        The trajectory's feature (value) vector ``xi``.
    success : bool
    message : str
    iterations : int
    solve_time : float
        Wall time of the solve [s].
    K, k : arrays (N, nu, nx), (N, nu), optional
        Feedback gains and feed-forward terms of ILQG's last backward pass:
        ``u = u_bar + k + K (x - x_bar)`` about the trajectory ``(x_bar, u_bar)`` it was
        taken at.  On convergence that pass's full step is still applied (its expected
        decrease is below ``tol``), so ``u`` is ``u_bar + k`` rolled out, and the
        feedback policy about the returned trajectory is ``u_t = u[t] + K[t] (x - x[t])``
        to first order in ``k``.  ``None`` from DMS, and when the gains are not finite.
    log : sequence of dict
        Per-iteration record (solver specific; ILQG's C loop builds each dict when read,
        and ``list(log)`` gives plain dicts).
    """

    x: np.ndarray
    u: np.ndarray
    cost: float
    features: np.ndarray
    success: bool
    message: str
    iterations: int
    solve_time: float
    K: np.ndarray | None = None
    k: np.ndarray | None = None
    log: Sequence[dict] = field(default_factory=list)
    solver: str = ""

    def __repr__(self) -> str:
        return (f"OCPResult(solver={self.solver!r}, success={self.success}, "
                f"message={self.message!r}, cost={self.cost:.6g}, "
                f"iterations={self.iterations}, solve_time={self.solve_time:.3g}s)")


def _numbers(name: str, value, shape: str) -> np.ndarray:
    """``value`` as a float array (a copy), or a ``ValueError`` naming ``name``.

    Refuses ``None`` and strings (numpy reads "1.5" as 1.5, and ``None`` as a NaN of
    shape ()) and what numpy cannot read as numbers, quoting the value; ``shape`` (as
    text) is only for the message: :func:`models.plant.check_finite` checks it.
    """
    try:
        arr = np.array(value, dtype=float)
        if value is None or np.asarray(value).dtype.kind in "USV":
            raise TypeError
    except (TypeError, ValueError):
        got = "None" if value is None else f"{type(value).__name__} {reprlib.repr(value)}"
        raise ValueError(f"{name}: must be numbers of shape {shape}, got {got}") from None
    return arr


def scalar(value: object) -> object:
    """A 0-d array as its Python scalar, for option checks (``np.array(50)`` is a number)."""
    return value.item() if isinstance(value, np.ndarray) and value.ndim == 0 else value


def check_problem(problem: object) -> None:
    """A ``TypeError`` naming ``problem`` unless it is an :class:`OCP` (for the solvers)."""
    if not isinstance(problem, OCP):
        raise TypeError(f"problem: expected an OCP, got {type(problem).__name__}")


def initial_controls(problem: OCP,
                     initial_guess: OCPResult | ArrayLike | None = None) -> np.ndarray:
    """Controls (N, nu) to start from: a previous result, an array, or the box midpoint.

    An array must have shape (N, nu), or (N,) for a single control: any other shape
    of the same size (a transposed (nu, N) guess, a flattened one) would be reshaped
    into a scrambled warm start, so it is a ``ValueError`` naming ``initial_guess``.
    Without a guess each control starts at its box's midpoint, or at its finite bound
    when the other is infinite (0 when both are).  Guesses are clipped to the box.
    """
    lo, hi = problem.plant.control_bounds
    shape = (problem.horizon, problem.plant.nu)
    if initial_guess is None:
        finite_lo, finite_hi = (np.where(np.isfinite(lo), lo, 0.0),
                                np.where(np.isfinite(hi), hi, 0.0))
        mid = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (finite_lo + finite_hi),
                       np.where(np.isfinite(lo), lo, finite_hi))
        u = np.tile(mid, (problem.horizon, 1))
    else:
        u = initial_guess.u if isinstance(initial_guess, OCPResult) else initial_guess
        u = _numbers("initial_guess", u, f"{shape}" + (f" or ({shape[0]},)" if shape[1] == 1
                                                      else ""))
        if shape[1] == 1 and u.shape == shape[:1]:
            u = u[:, None]
        u = check_finite("initial_guess", u, shape)
    return np.clip(u, lo, hi)
