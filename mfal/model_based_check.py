"""Checks of a model-free oracle against a model, for simulation studies only.

The model-free oracle (Algorithm 3) values its greedy policy by LSTDf on data (eq. 11).  Where
a model of the demonstrator exists, as in a simulation study, :func:`greedy_policy_check`
rolls that policy out on the model and compares: LSTDf's estimate against the rollout's
features (the evaluation's error) and, given the expert's values, the rollout against them
(the policy's own gap).  This is what issue 6's diagnostic measures on the wrist, and what a new
plant's model-free settings should be checked with before their weights are trusted
(``benchmarks/new_plant_mf.py``).  It is named ``model_based*`` because it needs a plant:
nothing on the model-free side imports it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from models.plant import INTEGRATORS, Plant

from .model_free import ModelFreeOracle

__all__ = ["PolicyCheck", "RolloutDiverged", "greedy_policy_check"]


class RolloutDiverged(ValueError):
    """The greedy policy's rollout on the plant left the finite states (a finding about the
    policy and the plant, not a bad input)."""


@dataclass(frozen=True)
class PolicyCheck:
    """Outcome of :func:`greedy_policy_check`; feature vectors are means over the starts.

    Attributes
    ----------
    weights : array (n,)
        As given (not normalised; the greedy policy does not depend on their scale).
    estimated : array (n,)
        The oracle's ``v(w)`` (by LSTDf, on the predicted path with ``evaluation="path"``,
        or of the planned paths with ``"plan"``).
    rolled_out : array (n,)
        The features of the oracle's greedy policy rolled out on the plant (with ``"plan"``,
        of its planned controls applied open-loop).
    evaluation_error : array (n,)
        ``(estimated - rolled_out) / scales`` (the cost basis' feature ranges).
    policy_gap : array (n,) or None
        ``(rolled_out - expert_values) / scales``, if the expert's values were given.
    states : array (K, N + 1, nx)
    controls : array (K, N, nu)
    """

    weights: np.ndarray
    estimated: np.ndarray
    rolled_out: np.ndarray
    evaluation_error: np.ndarray
    policy_gap: np.ndarray | None
    # the trajectories stay out of the repr, which shows the feature vectors only
    states: np.ndarray = field(repr=False)
    controls: np.ndarray = field(repr=False)


def greedy_policy_check(oracle: ModelFreeOracle, plant: Plant, weights: ArrayLike, *,
                        expert_values: ArrayLike | None = None, integrator: str = "rk4",
                        substeps: int = 1) -> PolicyCheck:
    """Roll the oracle's greedy policy for ``weights`` out on ``plant`` and compare.

    Parameters
    ----------
    oracle : ModelFreeOracle
        Called once with ``weights``; its greedy policy then acts at the visited states
        (with ``evaluation="plan"``, its planned controls are applied open-loop).
        Its ``last`` record and call count are restored afterwards.
    plant : Plant
        The model to roll out on (in a simulation study, the demonstrator's own), at the
        oracle's control period ``transitions.dt``, from its start states.
    weights : array (n,)
    expert_values : array (n,), optional
        The expert's feature values ``ve`` (eq. 5), for the policy's gap.
    integrator, substeps
        As :meth:`models.plant.Plant.discretize`.

    Returns
    -------
    PolicyCheck

    Raises
    ------
    RolloutDiverged
        If the rollout leaves the finite states (a ``ValueError``, as bad inputs are).
    """
    if not isinstance(oracle, ModelFreeOracle):
        raise TypeError(f"oracle: expected a ModelFreeOracle, got {type(oracle).__name__}")
    if not isinstance(plant, Plant):
        raise TypeError(f"plant: expected a Plant, got {type(plant).__name__}")
    data = oracle.transitions
    if (plant.nx, plant.nu) != (data.nx, data.nu):
        raise ValueError(f"plant: has nx = {plant.nx}, nu = {plant.nu}, but the oracle's "
                         f"transitions have nx = {data.nx}, nu = {data.nu}")
    basis = oracle.cost_basis
    if expert_values is not None:
        expert_values = np.asarray(expert_values, dtype=float)
        if expert_values.shape != (basis.size,) or not np.all(np.isfinite(expert_values)):
            raise ValueError(f"expert_values: expected {basis.size} finite values, got "
                             f"{expert_values.tolist()}")
    if integrator not in INTEGRATORS:  # before the oracle's call, in this function's name
        raise ValueError(f"integrator: expected 'rk4' or 'euler', got {integrator!r}")
    step = plant.discretize(data.dt, integrator, substeps).map(len(oracle.start_states))
    # the oracle is left as it was: MWAL's last record stays its last; the call is cold (a
    # plan oracle would start from the last plan, and the check would depend on MWAL's path)
    last, calls, failures = oracle.last, oracle.calls, oracle.plan_failures
    try:
        oracle.last = None
        estimated = oracle(weights)
        record = oracle.last
    finally:
        oracle.last, oracle.calls, oracle.plan_failures = last, calls, failures
    x = np.array(oracle.start_states, dtype=float)
    states, controls = [x], []
    planned = record.diagnostics.get("planned_controls")  # evaluation="plan": open loop
    for t in range(oracle.horizon):
        u = oracle.action(t, x, record) if planned is None else planned[:, t]
        x = np.asarray(step(x.T, u.T)).T
        if not np.all(np.isfinite(x)):
            raise RolloutDiverged(f"plant: the rollout of the oracle's policy left the finite "
                                  f"states at step {t + 1} of {oracle.horizon} (the plant "
                                  f"diverges under the policy's controls)")
        states.append(x)
        controls.append(u)
    states, controls = np.stack(states, 1), np.stack(controls, 1)
    rolled_out = basis.evaluate(states, controls, data.dt).mean(axis=0)
    gap = None if expert_values is None else (rolled_out - expert_values) / basis.scales
    return PolicyCheck(record.weights, estimated, rolled_out,
                       (estimated - rolled_out) / basis.scales, gap, states, controls)
