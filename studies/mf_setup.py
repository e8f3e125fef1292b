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

__all__ = ["data_box", "laplacian_oracle", "td_score"]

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


def td_score(cost_basis: CostBasis, start_states, horizon: int, options: dict,
             rng: np.random.Generator, weights):
    """``(train, test) -> held-out TD error`` of the oracle at ``weights`` (cross-validation)."""
    def score(train: Transitions, test: Transitions) -> float:
        oracle = laplacian_oracle(train, cost_basis, start_states, horizon, options, rng,
                                  holdout=test)
        oracle(np.asarray(weights, dtype=float))
        return float(oracle.last.diagnostics["td_error"])
    return score
