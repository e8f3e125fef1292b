"""The greedy policy's features along its predicted path: an alternative to LSTDf.

Algorithm 3's step 6 values each cost feature of the greedy policy by LSTDf, backups of
that feature's value over the whole data box (eqs. 8, 11).  Where the policy's value of
one feature is far from smooth over the box (a terminal accuracy ``|q_N - q*|_eps`` is a
narrow valley; bang-bang actions switch between branches that trade the features
differently), each backup's projection smooths it, and the smoothing adds up: on the
README's pendulum LSTDf overstates the accuracy feature of its greedy policy by 0.9 of
its range, on the wrist by 0.17 and the effort by 0.19 (``docs/evidence.md``).

Here the same regression predicts the policy's own path from each start state instead.
With ``P = (A + ridge)^-1 Phi^T`` (LSTDf's projection) and the policy acting at the
predicted states,

    x_0 given,  u_t = pi_t(xhat_t),  r_0 = phi(x_0, u_0),
    xhat_{t+1} = r_t P Xbar,  r_{t+1} = sum_m (r_t P)_m phi(xbar_m, u_{t+1}),

where ``Xbar`` stacks the samples' next states.  ``xhat_s`` is exactly what LSTDf returns
for the terminal cost ``x`` (each coordinate) at horizon ``s`` under the open-loop actions
``u_0..u_{s-1}`` (without the value clip): the backward pass of eq. (11), associated
from the front.  The features are then the cost basis evaluated on the predicted path
(``h(xhat_N)``, the running features on consecutive predicted states), as a rollout would
score a trajectory.  Nothing but the transitions, the cost basis and the start states
enters; no dynamics model is fitted beyond LSTD's own projection.

The prediction is exact where ``E[x' | x, u]`` lies in the span of the features (LQR with
a quadratic basis); otherwise it carries the regression's own error (on the wrist, seed 0
of the study's data, the predicted angle stays within 1.8 deg of the true path, 8.4 deg on
seed 2).  With noisy transitions, ``h`` of the mean path also differs from the mean of
``h`` (Jensen): the plug-in values the mean path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ocp.features import CostBasis

from .lspi import LSPIf
from .policy import GreedyPolicy, check_policy

__all__ = ["PredictedPaths", "path_values", "predicted_paths"]


@dataclass
class PredictedPaths:
    """The greedy policy's predicted path from each of K start states."""

    states: np.ndarray             # (K, N + 1, nx) x_hat_t
    controls: np.ndarray           # (K, N, nu) u_t = pi_t(x_hat_t)
    features: np.ndarray           # (K, N, size) r_t, whose regression predicts x_hat_{t+1}
    values: np.ndarray | None = None  # (K, size) the cost features of each path


def _averaged_next_features(lspi: LSPIf, weights: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``sum_m weights[k, m] phi(xbar_m, u_k)`` (K, size) over the samples' next states."""
    form = getattr(lspi.greedy_next, "form", None)
    if hasattr(form, "averaged_features"):  # a factored form: K rows, not K M
        return form.averaged_features(weights, u)
    K, M = weights.shape
    phi = lspi.basis(np.tile(lspi.x_next, (K, 1)), np.repeat(u, M, axis=0))
    return np.einsum("km,kms->ks", weights, phi.reshape(K, M, -1))


def predicted_paths(lspi: LSPIf, policy: GreedyPolicy,
                    projection: ArrayLike | None = None) -> PredictedPaths:
    """The greedy policy's path from each start state, predicted by LSTD's regression.

    Parameters
    ----------
    lspi : LSPIf
        Its evaluation projection (``evaluation_ridge``) makes the prediction; one fold
        only (not with ``cross_fit``).
    policy : GreedyPolicy
        From ``lspi.optimise``; it acts at the predicted states.
    projection : array (size, M), optional
        Another regression than the evaluation's, e.g. ``lspi.projection(1e-4)``.

    Returns
    -------
    PredictedPaths
        ``values`` left ``None``.

    Raises
    ------
    ValueError
        For a policy of other data or horizon, with ``cross_fit``, or when the prediction
        leaves the finite numbers.
    """
    check_policy(lspi, policy)
    if len(lspi.fold_rows) != 1:
        raise ValueError("cross_fit: the predicted path uses one fit of all samples; "
                         "give cross_fit=False with evaluation='path'")
    P = lspi.evaluation_projections[0] if projection is None else np.asarray(projection, float)
    if P.shape != (lspi.basis.size, lspi.x.shape[0]):
        raise ValueError(f"projection: expected shape {(lspi.basis.size, lspi.x.shape[0])}, "
                         f"got {P.shape}")
    readout = P @ lspi.x_next                     # (size, nx): one step of E[x']
    N, K = lspi.horizon, lspi.start_states.shape[0]
    nx, nu = lspi.x.shape[1], lspi.lower.size
    states, controls = np.empty((K, N + 1, nx)), np.empty((K, N, nu))
    features = np.empty((K, N, lspi.basis.size))
    states[:, 0], controls[:, 0] = lspi.start_states, policy.start_actions
    r = np.asarray(policy.start_features, float)  # (K, size)
    for t in range(1, N + 1):
        features[:, t - 1] = r
        states[:, t] = r @ readout
        if not np.all(np.isfinite(states[:, t])):
            raise ValueError(f"predicted path: not finite at step {t} (the regression "
                             f"extrapolates without bound; add samples or ridge)")
        if t == N:
            break
        controls[:, t] = lspi.act(policy, t, states[:, t])
        # (K, M): each sample's share of E[.], then its next state's features under u_t
        r = _averaged_next_features(lspi, r @ P, controls[:, t])
    return PredictedPaths(states, controls, features)


def path_values(lspi: LSPIf, policy: GreedyPolicy, cost_basis: CostBasis, dt: float,
                projection: ArrayLike | None = None) -> PredictedPaths:
    """The cost features of the greedy policy's predicted path from each start state.

    Parameters
    ----------
    lspi, policy, projection
        As :func:`predicted_paths`.
    cost_basis : CostBasis
        The features ``xi``, evaluated on each predicted path as on a rollout.
    dt : float
        The transitions' control period.

    Returns
    -------
    PredictedPaths
        With ``values`` (K, size), terminal features first.
    """
    if not isinstance(cost_basis, CostBasis):
        raise TypeError(f"cost_basis: expected CostBasis, got {type(cost_basis).__name__}")
    paths = predicted_paths(lspi, policy, projection)
    paths.values = cost_basis.evaluate(paths.states, paths.controls, dt)
    return paths
