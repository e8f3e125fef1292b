"""A model-free check of LSTDf's values: the same greedy policy on its predicted path.

:func:`mfal.model_based_check.greedy_policy_check` measures LSTDf's error (Algorithm 3,
step 6) against rollouts on a model, which recordings do not have.  Here the same greedy
policy is valued twice from the data alone: by LSTDf over the box, and on its path from each
start state as LSTD's regression predicts it (:mod:`mfal.path_values`, with a weak ridge of
its own).  Their difference estimates LSTDf's error.  On the wrist study's data at ``w*``
(20 draws) it tracks the error against rollouts on the true wrist with correlations 0.98 /
0.94 / 0.999 per feature across draws and a root-mean-square difference of 0.012 / 0.006 /
0.003 of the features' ranges (at most 0.023 / 0.011 / 0.007), where the error itself
averages +0.17 / +0.04 / +0.19 (docs/evidence.md).  That holds for
:class:`mfal.product_basis.QuadraticInControls`; with the graph Laplacian the predicted path
errs as much as LSTDf does, and the difference means nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from .demonstrations import check_real
from .model_free import ModelFreeOracle
from .path_values import PredictedPaths, path_values

__all__ = ["EvaluationCheck", "evaluation_check"]


@dataclass(frozen=True)
class EvaluationCheck:
    """Outcome of :func:`evaluation_check`; feature vectors are means over the starts.

    Attributes
    ----------
    weights : array (n,)
        As given.
    lstd : array (n,)
        LSTDf's values of the greedy policy at the oracle's ``evaluation_ridge`` (its
        ``v(w)`` with ``evaluation="lstd"``; with ``"path"`` the difference is not that
        oracle's error).
    path : array (n,)
        The same policy's features on its predicted path.
    difference : array (n,)
        ``(lstd - path) / scales``: the estimate of LSTDf's error, signed, in units of each
        feature's range.
    path_leverage : float
        The largest leverage of the path's features in the path's regression.  Far above 1
        the path is extrapolated from the data and the difference means nothing (the sensor
        study's mixed channels: 1e2 to 1e10); on the wrist it is 0.31-1.47 over 20 draws,
        the differences within 0.016 of the rollout-based error at the largest.
    paths : PredictedPaths
        The predicted paths, with the features' values.
    """

    weights: np.ndarray
    lstd: np.ndarray
    path: np.ndarray
    difference: np.ndarray
    path_leverage: float
    paths: PredictedPaths = field(repr=False)  # arrays of every path: not in the repr


def evaluation_check(oracle: ModelFreeOracle, weights: ArrayLike, *,
                     path_ridge: float = 1e-4) -> EvaluationCheck:
    """LSTDf's values of the oracle's greedy policy for ``weights`` against its predicted path.

    Parameters
    ----------
    oracle : ModelFreeOracle
        Any step 6 (``evaluation``): the check values its greedy policy both ways.  Its
        ``last`` record and call count are left as they were.
    weights : array (n,)
        Non-negative, not all zero (as for the oracle).
    path_ridge : float
        Relative ridge of the path's prediction (the evaluation ridge at which the path was
        measured; the oracle's own ridges are unchanged).

    Returns
    -------
    EvaluationCheck
    """
    if not isinstance(oracle, ModelFreeOracle):
        raise TypeError(f"oracle: expected a ModelFreeOracle, got {type(oracle).__name__}")
    path_ridge = check_real("path_ridge", path_ridge, minimum=0)
    if len(oracle.lspi.fold_rows) != 1:
        raise ValueError("oracle: the predicted path uses one fit of all samples; the check "
                         "needs an oracle with cross_fit=False")
    w = oracle._check_weights(weights)
    lspi = oracle.lspi
    policy = lspi.optimise(oracle.running_costs @ w, oracle.terminal_costs @ w)
    lstd, _ = lspi.evaluate(policy, oracle.running_costs, oracle.terminal_costs)
    projection = lspi.projection(path_ridge)
    paths = path_values(lspi, policy, oracle.cost_basis, oracle.transitions.dt, projection)
    # the path's own leverage, at its ridge: LSTDf's start_leverage says nothing about t > 0
    feats = paths.features.reshape(-1, paths.features.shape[-1])
    leverage = float(lspi.leverage(feats, ridge=path_ridge).max())
    scales = oracle.cost_basis.scales
    lstd, path = lstd.mean(axis=0), paths.values.mean(axis=0)
    return EvaluationCheck(np.array(weights, dtype=float).ravel(), lstd, path,
                           (lstd - path) / scales, leverage, paths)
