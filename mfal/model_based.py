"""Model-based value oracle (Algorithm 1, steps 5-6) and expert demonstrations.

The oracle optimises a policy for the current weights on a dynamics model
(ILQG, warm-started from the previous MWAL iteration) and estimates its value
vector by Monte Carlo rollouts of the feedback policy on that same model.  The
model may be wrong, which is the paper's point: this is the only module of
:mod:`mfal` that needs one.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

import ocp
from models.plant import Plant
from ocp.features import CostBasis
from ocp.problem import OCP, OCPResult

from .bases import _check_rows
from .demonstrations import Demonstrations, check_whole

__all__ = ["ModelBasedOracle", "expert_demonstrations", "policy_rollouts", "get_solver"]


def get_solver(solver: str | Callable) -> Callable:
    """``"ilqg"`` or ``"dms"`` (or a solver function) -> the solver function."""
    if callable(solver):
        return solver
    fn = getattr(ocp, f"solve_{solver}", None)
    if fn is None:
        raise ValueError(f"solver: unknown solver {solver!r} (expected 'ilqg' or 'dms')")
    return fn


def _process_noise(process_noise, nx: int) -> np.ndarray:
    """``process_noise`` as a non-negative finite std per state (nx,); ValueError otherwise."""
    try:
        sigma = np.asarray(process_noise, dtype=float)
    except (TypeError, ValueError):
        sigma = np.full(2, np.nan)  # reported below
    if sigma.ndim > 1 or sigma.size not in (1, nx) or not np.all(np.isfinite(sigma)) \
            or np.any(sigma < 0):
        raise ValueError(f"process_noise: expected a non-negative finite std, a scalar or {nx} "
                         f"values (one per state), got {process_noise!r}")
    return np.broadcast_to(sigma.ravel(), (nx,))


def policy_rollouts(problem: OCP, plan: OCPResult, rollouts: int, process_noise: ArrayLike,
                    rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Monte Carlo rollouts of a plan's policy on ``problem``'s model.

    The policy is ``u_t = clip(u_bar_t + K_t (x_t - x_bar_t))`` with the plan's
    gains (open loop when it has none); ``process_noise`` is the std of an
    additive Gaussian state perturbation per step (scalar or (nx,)).

    Returns ``x`` (R, N+1, nx) and ``u`` (R, N, nu).
    """
    plant, N = problem.plant, problem.horizon
    lo, hi = plant.control_bounds
    sigma = _process_noise(process_noise, plant.nx)
    rollouts = check_whole("rollouts", rollouts, 1)
    step = problem.step.map(rollouts)
    X = np.empty((rollouts, N + 1, plant.nx))
    U = np.empty((rollouts, N, plant.nu))
    X[:, 0] = problem.x0
    for t in range(N):
        u = np.tile(plan.u[t], (rollouts, 1))
        if plan.K is not None:
            u = u + (X[:, t] - plan.x[t]) @ plan.K[t].T
        U[:, t] = np.clip(u, lo, hi)
        X[:, t + 1] = np.asarray(step(X[:, t].T, U[:, t].T)).T
        if sigma.any():
            X[:, t + 1] += rng.normal(size=(rollouts, plant.nx)) * sigma
    return X, U


class ModelBasedOracle:
    """``w -> v(w)`` by optimisation and Monte Carlo on a (possibly wrong) model.

    Parameters
    ----------
    plant : Plant
        The learner's model of the demonstrator.
    basis : CostBasis
    start_states : array (K, nx)
        The demonstrations' start states.
    dt : float
    horizon : int
    solver : {"ilqg", "dms"} or callable
    rollouts : int
        Monte Carlo rollouts per start state.  With no process noise the
        rollout is deterministic and one suffices.
    process_noise : float or array (nx,)
    seed : int
    warm_start : bool
        Start each solve from the previous iteration's plan for that start.
    **solver_options
        Passed to the solver.

    Attributes
    ----------
    plans : list of OCPResult
        The last plan per start state.
    failures : int
        Solves that reported ``success=False`` so far (their last iterate is used).
    total_iterations : int
    """

    def __init__(self, plant: Plant, basis: CostBasis, start_states: ArrayLike, dt: float,
                 horizon: int, *, integrator: str = "rk4", substeps: int = 1,
                 solver: str | Callable = "ilqg", rollouts: int = 1,
                 process_noise: ArrayLike = 0.0, seed: int = 0,
                 warm_start: bool = True, **solver_options):
        starts = _check_rows("start_states", start_states, plant.nx)  # as ModelFreeOracle
        self.problems = [OCP(plant, basis, np.ones(basis.size) / basis.size, x0, dt, horizon,
                             integrator, substeps) for x0 in starts]
        self.cost_basis = basis
        self.solve = get_solver(solver)
        self.solver_options = solver_options
        self.rollouts = check_whole("rollouts", rollouts, 1)
        self.process_noise = _process_noise(process_noise, plant.nx)
        self.rng = np.random.default_rng(check_whole("seed", seed, 0))
        self.warm_start = warm_start
        self.plans: list[OCPResult | None] = [None] * len(self.problems)
        self.failures = 0
        self.total_iterations = 0
        self.calls = 0

    def plan(self, weights: ArrayLike) -> list[OCPResult]:
        """Optimal plans for ``weights`` from every start state."""
        for i, base in enumerate(self.problems):
            problem = base.replace(weights=weights)
            guess = self.plans[i] if self.warm_start else None
            result = self.solve(problem, initial_guess=guess, **self.solver_options)
            self.failures += not result.success
            self.total_iterations += result.iterations
            self.plans[i] = result
        self.calls += 1
        return self.plans

    def __call__(self, weights: ArrayLike) -> np.ndarray:
        """The value vector ``v`` (size,) for ``weights``: the mean over the start states of
        the cost features of each plan, the mean over ``rollouts`` noisy rollouts of its
        feedback policy when there is process noise (Algorithm 1's Monte Carlo step)."""
        plans = self.plan(weights)
        noisy = np.any(np.asarray(self.process_noise) != 0)
        values = []
        for base, plan in zip(self.problems, plans):
            if not noisy and self.rollouts == 1:
                values.append(plan.features)
                continue
            problem = base.replace(weights=weights)
            X, U = policy_rollouts(problem, plan, self.rollouts, self.process_noise, self.rng)
            values.append(problem.basis.evaluate(X, U, problem.dt).mean(axis=0))
        return np.mean(values, axis=0)


def expert_demonstrations(plant: Plant, basis: CostBasis, weights: ArrayLike,
                          start_states: Sequence, dt: float, horizon: int, *,
                          solver: str | Callable = "ilqg", integrator: str = "rk4",
                          sensor_noise: float = 0.0, rng: np.random.Generator | None = None,
                          **solver_options) -> Demonstrations:
    """Optimal trajectories under the true weights on the true plant (the simulated expert).

    ``sensor_noise`` adds Gaussian measurement noise (std, in the recorded
    units) to the returned states and controls, not to the dynamics.

    Raises
    ------
    RuntimeError
        If a plan fails: a demonstration must be optimal to be evidence.
    """
    try:
        noise_ok = bool(np.isfinite(float(sensor_noise)) and sensor_noise >= 0)
    except (TypeError, ValueError):
        noise_ok = False
    if not noise_ok:
        raise ValueError(f"sensor_noise: must be a non-negative finite std, got {sensor_noise!r}")
    solve = get_solver(solver)
    X, U = [], []
    for x0 in _check_rows("start_states", start_states, plant.nx):
        result = solve(OCP(plant, basis, weights, x0, dt, horizon, integrator),
                       **solver_options)
        if not result.success:
            raise RuntimeError(f"expert plan from x0={x0} failed: {result.message}")
        X.append(result.x)
        U.append(result.u)
    X, U = np.array(X), np.array(U)
    if sensor_noise:
        rng = rng or np.random.default_rng(0)
        X = X + rng.normal(scale=sensor_noise, size=X.shape)
        U = U + rng.normal(scale=sensor_noise, size=U.shape)
    return Demonstrations(X, U, dt)
