"""The held-out TD error of an LSPIf policy: the paper's cross-validation (Section IV-B).

Algorithm 2 gives no fit diagnostic of its own; the paper resamples the auxiliary data
while the mean squared TD error on held-out transitions is large.  Here the error is
relative (over the targets' root mean square), all backup steps pooled.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .bases import _check_rows
from .greedy import GreedyStep
from .lspi import LSPIf
from .policy import GreedyPolicy

__all__ = ["holdout_transitions", "td_error"]


def holdout_transitions(lspi: LSPIf, x: ArrayLike, u: ArrayLike, x_next: ArrayLike) -> tuple:
    """Precompute held-out transitions for :func:`td_error`: (features, greedy step)."""
    x, u = (_check_rows("holdout x", x, lspi.x.shape[1]),
            _check_rows("holdout u", u, lspi.lower.size))
    x_next = _check_rows("holdout x_next", x_next, lspi.x.shape[1])
    return lspi.basis(x, u), GreedyStep(lspi.basis, x_next, lspi.lower, lspi.upper,
                                        **lspi.greedy_options)


def td_error(lspi: LSPIf, policy: GreedyPolicy, holdout: tuple, running_cost: ArrayLike,
             terminal_cost: ArrayLike) -> float:
    """Relative TD error of ``policy`` on held-out transitions, all steps pooled.

    ``sqrt(mean (phi(x,u)^T theta_t - j - V_{t+1}(xbar))^2) / sqrt(mean target^2)``
    with ``V_{t+1}`` the greedy value and ``V_N = h`` (the paper's cross-validation).
    """
    phi, greedy = holdout
    j = np.asarray(running_cost, float).ravel()
    h = np.asarray(terminal_cost, float).ravel()
    res, tgt = [], []
    for t in range(lspi.horizon):
        target = j + (h if t == lspi.horizon - 1 else greedy(policy.theta[t + 1])[2])
        res.append(phi @ policy.theta[t] - target)
        tgt.append(target)
    res, tgt = np.concatenate(res), np.concatenate(tgt)
    return float(np.sqrt(np.mean(res**2)) / max(np.sqrt(np.mean(tgt**2)), 1e-300))
