"""Building the model-free oracle of a study from data and a settings dict.

The learner's inputs are the transitions, the cost basis and the demonstrations'
start states; everything else here (the box of the basis, the control box of
the greedy step) is read off the transitions themselves.
"""

from __future__ import annotations

import inspect

import numpy as np

from mfal.bases import GraphLaplacian
from mfal.demonstrations import Transitions
from mfal.model_free import ModelFreeOracle
from ocp.features import CostBasis

__all__ = ["TDScore", "data_box", "laplacian_oracle"]

# keyword options of the oracle itself; every other option configures the basis
ORACLE_KEYS = tuple(name for name, p in inspect.signature(ModelFreeOracle).parameters.items()
                    if p.kind is p.KEYWORD_ONLY and name != "holdout")


def data_box(transitions: Transitions, margin: float = 0.05):
    """Per-dimension box of ``z = (x, u)`` spanned by the data, widened by ``margin``."""
    z = np.hstack([transitions.x, transitions.u])
    lo, hi = z.min(axis=0), z.max(axis=0)
    pad = margin * np.maximum(hi - lo, 1e-9)
    return lo - pad, hi + pad


def laplacian_oracle(transitions: Transitions, cost_basis: CostBasis, start_states,
                     horizon: int, options: dict, rng: np.random.Generator,
                     holdout: Transitions | None = None, control_box=None) -> ModelFreeOracle:
    """A graph-Laplacian :class:`ModelFreeOracle` configured by ``options``.

    ``options`` holds the basis parameters (``n_eigenvectors``, ``k``,
    ``kernel_width``, ``reference``, ``constant``) and the oracle's keyword options
    (``candidates``, ``refine``, ``ridge``, ``clip_values``, ...).  Reference samples are drawn in the data's box.
    """
    opts = dict(options)
    oracle_kw = {k: opts.pop(k) for k in list(opts) if k in ORACLE_KEYS}
    lo, hi = data_box(transitions)
    basis = GraphLaplacian(opts.pop("n_eigenvectors"), rng=rng, scale=(lo, hi), **opts)
    if control_box is None:  # the recorded controls' range
        control_box = (transitions.u.min(axis=0), transitions.u.max(axis=0))
    return ModelFreeOracle(transitions, cost_basis, basis, start_states, horizon, control_box,
                           holdout=holdout, **oracle_kw)


class TDScore:
    """``(train, test) -> held-out TD error`` of the oracle at ``weights`` (cross-validation).

    Keeps the lowest-scoring attempt's oracle: ``subsample_with_validation`` returns
    that attempt (the accepted one is the first at or below the threshold, so also
    the lowest), and learning then uses the very fit that was validated, not a refit
    on new random reference samples.
    """

    def __init__(self, cost_basis: CostBasis, start_states, horizon: int, options: dict,
                 rng: np.random.Generator, weights):
        self.args = (cost_basis, start_states, horizon, options, rng)
        self.weights = np.asarray(weights, dtype=float)
        self.best: tuple[float, Transitions, ModelFreeOracle] | None = None

    def __call__(self, train: Transitions, test: Transitions) -> float:
        oracle = laplacian_oracle(train, *self.args, holdout=test)
        oracle(self.weights)
        score = float(oracle.last.diagnostics["td_error"])
        if np.isfinite(score) and (self.best is None or score < self.best[0]):
            self.best = (score, train, oracle)
        return score

    def oracle_for(self, train: Transitions, test: Transitions) -> ModelFreeOracle:
        """The oracle scored on ``train`` (the subsample that validation returned).

        When no attempt scored finitely there is none to reuse, and a fresh one is fit.
        """
        if self.best is not None and self.best[1] is train:
            return self.best[2]
        return laplacian_oracle(train, *self.args, holdout=test)
