"""Model-free value oracle for MWAL (paper Algorithm 3, steps 5-6).

``oracle(w) -> v``: LSPIf on the auxiliary transitions with costs
``j_m = w . xi_running(x_m, u_m, xbar_m) dt`` and terminal ``w . h(xbar_m)``
(step 5), then LSTDf of that greedy policy for every cost feature in one
backward pass (step 6); ``v_i`` is the mean of ``V_0^i`` over the
demonstrations' start states.  With ``evaluation="path"`` step 6 instead scores
the greedy policy's path from each start state as LSTD's regression predicts it
(:mod:`mfal.path_values`); with ``evaluation="plan"`` the policy itself is replaced by
open-loop controls planned on that prediction (:mod:`mfal.path_planning`, beyond the
paper), and ``v`` scores their predicted paths.  Costs come from the recorded transitions through
the shared :class:`ocp.CostBasis` (``xdot = (xbar - x) / dt``); no dynamics
model is evaluated anywhere in this module.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ocp.features import CostBasis

from .bases import ValueBasis, _check_rows
from .demonstrations import Transitions, check_flag
from .lspi import GreedyPolicy, LSPIf
from .path_planning import PathPlanner, is_positive_integer
from .path_values import path_values, predicted_paths
from .td_error import holdout_transitions, td_error

__all__ = ["EVALUATIONS", "ModelFreeOracle", "OracleRecord"]

# how step 6 values the greedy policy's features: LSTDf over the box, or its predicted path;
# or planned controls on that prediction instead of the greedy policy
EVALUATIONS = ("lstd", "path", "plan")


@dataclass
class OracleRecord:
    """One oracle call: weights, value vector, the greedy policy and diagnostics."""

    weights: np.ndarray
    values: np.ndarray            # (size,) v
    start_values: np.ndarray      # (K, size) V_0^i at each start state
    policy: GreedyPolicy
    diagnostics: dict = field(default_factory=dict)


class ModelFreeOracle:
    """``w -> v(w)`` from transitions alone (LSPIf, then LSTDf or the predicted path).

    Parameters
    ----------
    transitions : Transitions
        Auxiliary data ``aD``.
    cost_basis : CostBasis
        The features ``xi`` (terminal first, then running).
    value_basis : ValueBasis
        ``phi(x, u)`` for the action values, e.g. :class:`mfal.bases.GraphLaplacian`.
    start_states : array (K, nx)
        The demonstrations' start states.
    horizon : int
        Number of control steps ``N`` (of length ``transitions.dt``).  It and
        ``transitions.dt`` must be the demonstrations' (``N dt`` their duration): the
        oracle sees only their start states, so it cannot check, and a mismatch values
        another task (the LQR case at N = 3 instead of 2 learns (0.67, 0.33) for (0.8, 0.2)).
    control_bounds : (lo, hi)
        Box of the greedy step.
    ridge : float, optional
        Relative ridge on ``A`` (see :class:`mfal.lspi.LSPIf`); default
        ``value_basis.default_ridge``.
    evaluation_ridge : float, optional
        A different ridge for LSTDf (step 6) than for LSPIf (step 5); default ``ridge``.
    evaluation : {"lstd", "path", "plan"}
        Step 6: ``"lstd"``, LSTDf of every cost feature (the paper's); ``"path"``, the cost
        basis on the greedy policy's path from each start state as LSTD's regression
        predicts it (:mod:`mfal.path_values`; needs ``cross_fit=False``).  Calls then record
        ``diagnostics["predicted_states"]``, ``["predicted_controls"]`` and
        ``["path_leverage"]``, the largest leverage of the path's features (as
        ``start_leverage``, along the whole path).  Measured with
        :class:`mfal.product_basis.QuadraticInControls` (the wrist study's basis) and
        ``evaluation_ridge=1e-4``; with the graph Laplacian it was not more accurate, and
        several times slower (docs/evidence.md).  ``"plan"``: for each start state the
        open-loop controls minimising ``w . xi`` of their predicted path (L-BFGS-B from the
        greedy policy's predicted controls or the last call's plan, whichever costs less
        there, :class:`mfal.path_planning.PathPlanner`), and
        ``v`` their predicted features; needs a ``QuadraticInControls`` basis and
        ``cross_fit=False``.  Calls record ``diagnostics["planned_states"]``,
        ``["planned_controls"]``, ``["path_leverage"]``, ``["plan_success"]`` and
        ``["plan_iterations"]``; ``plan_failures`` counts the calls where some start's
        L-BFGS-B did not converge (a warm call that stops at ``plan_warm_iterations`` does
        not count).  ``action`` stays the greedy policy's, and so do the
        diagnostics ``start_leverage``, ``fit_residual`` and ``td_error``.  Each call starts
        from the last call's plan where that costs less, so a call's value depends (within
        L-BFGS-B's tolerance, and where the prediction has several local optima) on the
        calls before it: set ``last = None`` for a cold call.
    plan_leverage_weight : float
        With ``"plan"``: the weight of the path's mean leverage in the planned cost
        (:class:`mfal.path_planning.PathPlanner`'s ``leverage_weight``).
    plan_warm_iterations : int, optional
        With ``"plan"``: L-BFGS-B's iterations per start in a warm call, one made when the
        last call left a plan (whichever guess each start then begins from, the last plan
        or the greedy path); a cold call (``last`` None) plans to convergence.  MWAL's
        weights move little between calls, so the plan goes on converging over them
        instead of within each (wrist, 20 trials: 10 iterations give MWAL's weight error
        0.0170 against 0.0174 to convergence, with a quarter of the L-BFGS-B iterations).
        ``plan_budget_stops`` counts the warm starts that stopped at the budget.  Default
        None: every call to convergence.
    candidates, refine, support_radius
        Greedy step options (:class:`mfal.lspi.GreedyStep`): the candidate search of bases
        not quadratic in ``u``; an explicit candidate array also replaces the closed
        form's box by that finite action set, which ``support_radius`` then holds near the
        samples' ``(x, u)`` too.
    cross_fit : bool
        Two-fold double estimation of the backups (:class:`mfal.lspi.LSPIf`).
    clip_values : bool, optional
        Clip bootstrapped values to the data's cost bounds (:class:`mfal.lspi.LSPIf`);
        default ``value_basis.default_clip_values`` (on for the graph Laplacian).
    holdout : Transitions, optional
        Held-out transitions; each call then reports their relative TD error.
    """

    def __init__(self, transitions: Transitions, cost_basis: CostBasis, value_basis: ValueBasis,
                 start_states: ArrayLike, horizon: int,
                 control_bounds: tuple[ArrayLike, ArrayLike], *, ridge: float | None = None,
                 candidates: int | ArrayLike = 11, refine: int = 2,
                 support_radius: float | None = None,
                 cross_fit: bool = False, clip_values: bool | None = None,
                 evaluation_ridge: float | None = None, evaluation: str = "lstd",
                 plan_leverage_weight: float = 0.0, plan_warm_iterations: int | None = None,
                 holdout: Transitions | None = None):
        if not isinstance(transitions, Transitions):
            raise TypeError(f"transitions: expected Transitions, got {type(transitions).__name__}")
        if not isinstance(cost_basis, CostBasis):
            raise TypeError(f"cost_basis: expected CostBasis, got {type(cost_basis).__name__}")
        if not isinstance(value_basis, ValueBasis):
            raise TypeError(f"value_basis: expected a ValueBasis, got "
                            f"{type(value_basis).__name__}")
        if value_basis.n_inputs != transitions.nx + transitions.nu:
            raise ValueError(f"value_basis: takes {value_basis.n_inputs} inputs but transitions "
                             f"have nx + nu = {transitions.nx + transitions.nu}")
        start_states = _check_rows("start_states", start_states, transitions.nx)
        if transitions.M == 0:
            raise ValueError("transitions: no samples (M = 0)")
        if not isinstance(evaluation, str) or evaluation not in EVALUATIONS:
            raise ValueError(f"evaluation: expected one of {', '.join(EVALUATIONS)}, got "
                             f"{evaluation!r}")
        if evaluation in ("path", "plan") and check_flag("cross_fit", cross_fit):
            raise ValueError(f"evaluation: {evaluation!r} predicts with one fit of all "
                             f"samples; it takes cross_fit=False")
        if evaluation == "plan" and (support_radius is not None or np.ndim(candidates) > 0):
            # the plan searches the control box; a finite action set would be ignored
            raise ValueError("evaluation: 'plan' optimises over the control box; it takes "
                             "neither a candidate array nor support_radius")
        if plan_warm_iterations is not None and (
                evaluation != "plan" or not is_positive_integer(plan_warm_iterations)):
            raise ValueError(f"plan_warm_iterations: a positive integer with evaluation='plan', "
                             f"got {plan_warm_iterations!r} with {evaluation!r}")
        self.plan_warm_iterations = plan_warm_iterations
        self.evaluation = evaluation
        # LSPIf first: it checks the horizon and the bounds before any cost is computed
        self.lspi = LSPIf(value_basis, transitions.x, transitions.u, transitions.x_next,
                          start_states, horizon, control_bounds, ridge=ridge,
                          candidates=candidates, refine=refine, support_radius=support_radius,
                          cross_fit=cross_fit, clip_values=clip_values,
                          evaluation_ridge=evaluation_ridge)
        self.transitions, self.cost_basis, self.value_basis = transitions, cost_basis, value_basis
        self.start_states, self.horizon = start_states, int(horizon)
        self.running_costs, self.terminal_costs = self._costs(transitions)
        self.holdout = None
        if holdout is not None:
            if not isinstance(holdout, Transitions):
                raise TypeError(f"holdout: expected Transitions, got {type(holdout).__name__}")
            if not np.isclose(holdout.dt, transitions.dt, rtol=1e-9, atol=0.0):
                raise ValueError(f"holdout: dt {holdout.dt!r} differs from the transitions' "
                                 f"{transitions.dt!r}")
            self.holdout = (holdout_transitions(self.lspi, holdout.x, holdout.u,
                                                holdout.x_next),
                            *self._costs(holdout))
        self.planner = (PathPlanner(self.lspi, cost_basis, transitions.dt,
                                    leverage_weight=plan_leverage_weight)
                        if evaluation == "plan" else None)
        self.calls, self.plan_failures, self.plan_budget_stops = 0, 0, 0
        self.last: OracleRecord | None = None

    def _costs(self, data: Transitions) -> tuple[np.ndarray, np.ndarray]:
        """Per-feature running (j_m) and terminal (h(xbar_m)) columns, each (M, size)."""
        b, M = self.cost_basis, data.M
        running = np.zeros((M, b.size))
        terminal = np.zeros((M, b.size))
        terminal[:, :b.n_terminal] = data.terminal_costs(b)
        running[:, b.n_terminal:] = data.running_costs(b)
        for name, arr in (("running", running), ("terminal", terminal)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"transitions: {name} costs are not finite")
        return running, terminal

    condition_number = property(lambda self: self.lspi.condition_number)

    def __call__(self, weights: ArrayLike) -> np.ndarray:
        """The value vector ``v`` (size,) of the greedy policy for ``weights``.

        ``weights`` must be non-negative numbers, not all zero (MWAL's simplex; the scale
        does not matter).  The record's ``diagnostics["start_leverage"]`` is the largest
        leverage of the start states' features in LSTDf's fit (:meth:`LSPIf.leverage`):
        above 1, some ``V_0^i`` is extrapolated from the data rather than fitted to it (too
        few or duplicated samples near the start states).
        """
        w = self._check_weights(weights)
        policy = self.lspi.optimise(self.running_costs @ w, self.terminal_costs @ w)
        diag = {}
        if self.evaluation == "plan":
            guess = predicted_paths(self.lspi, policy).controls
            warm = self.last is not None and "planned_controls" in self.last.diagnostics
            if warm:  # MWAL's weights move little between calls: the last plan is often closer
                guess = np.stack([guess, self.last.diagnostics["planned_controls"]])
            budget = self.plan_warm_iterations if warm else None
            plan = self.planner(w, guess, budget)
            start_values, path_features = plan.values, plan.features
            # a warm call's budget is not a failure: the next call goes on from its plan
            at_budget = (plan.status == 1) & (budget is not None)
            self.plan_failures += int(np.any(~plan.success & ~at_budget))
            self.plan_budget_stops += int(at_budget.sum())
            diag.update(planned_states=plan.states, planned_controls=plan.controls,
                        plan_success=plan.success, plan_iterations=plan.iterations)
        elif self.evaluation == "path":
            paths = path_values(self.lspi, policy, self.cost_basis, self.transitions.dt)
            start_values, path_features = paths.values, paths.features
            diag.update(predicted_states=paths.states, predicted_controls=paths.controls)
        else:
            start_values, _ = self.lspi.evaluate(policy, self.running_costs,
                                                 self.terminal_costs)
        if self.evaluation != "lstd":  # the largest leverage along the paths' features
            diag["path_leverage"] = float(self.lspi.leverage(
                path_features.reshape(-1, path_features.shape[-1])).max())
        v = start_values.mean(axis=0)
        diag.update(condition_number=self.condition_number,
                    fit_residual=policy.info["fit_residual"],
                    start_leverage=float(self.lspi.leverage(policy.start_features).max()))
        if self.holdout is not None:
            prepared, run, term = self.holdout
            diag["td_error"] = td_error(self.lspi, policy, prepared, run @ w, term @ w)
        self.calls += 1
        self.last = OracleRecord(w, v, start_values, policy, diag)
        return v

    def _check_weights(self, weights) -> np.ndarray:
        kind = np.asarray(weights).dtype.kind
        if kind not in "iuf":  # numpy would read "0.8" and True as numbers
            raise ValueError(f"weights: must be numbers, got {weights!r}")
        w = self.cost_basis.check_weights(weights)
        if np.any(w < 0) or not np.any(w > 0):
            raise ValueError(f"weights: must be non-negative and not all zero (MWAL's "
                             f"simplex), got {w.tolist()}")
        return w

    def action(self, t: int, states: ArrayLike, record: OracleRecord | None = None) -> np.ndarray:
        """The greedy policy ``pi_t`` of the last (or given) call at states (K, nx)."""
        record = record or self.last
        if record is None:
            raise ValueError("action: the oracle has not been called yet")
        if int(t) != t or not 0 <= int(t) < self.horizon:
            raise ValueError(f"t: must be in [0, {self.horizon - 1}], got {t}")
        return self.lspi.act(record.policy, int(t), states)
