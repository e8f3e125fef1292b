"""Building the model-free oracle of a study from data and a settings dict.

The learner's inputs are the transitions, the cost basis and the demonstrations'
start states; everything else here (the box of the basis, the control box of
the greedy step) is read off the transitions themselves.
"""

from __future__ import annotations

import inspect

import numpy as np
from numpy.typing import ArrayLike

from mfal.babbling import action_candidates
from mfal.bases import GraphLaplacian
from mfal.channels import control_whitening
from mfal.demonstrations import Transitions
from mfal.model_free import ModelFreeOracle
from mfal.product_basis import GaussianGrid, QuadraticInControls
from ocp.features import CostBasis

__all__ = ["BASES", "TDScore", "check_options", "data_box", "model_free_oracle"]

# keyword options of the oracle itself; every other option configures the basis
ORACLE_KEYS = tuple(name for name, p in inspect.signature(ModelFreeOracle).parameters.items()
                    if p.kind is p.KEYWORD_ONLY and name != "holdout")


def data_box(transitions: Transitions,
             margin: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension box of ``z = (x, u)`` spanned by the data, widened by ``margin``."""
    z = np.hstack([transitions.x, transitions.u])
    lo, hi = z.min(axis=0), z.max(axis=0)
    pad = margin * np.maximum(hi - lo, 1e-9)
    return lo - pad, hi + pad


def _laplacian(transitions: Transitions, options: dict, rng: np.random.Generator,
               control_box=None):
    lo, hi = data_box(transitions)
    _refuse_unknown(options, "laplacian")
    if "n_eigenvectors" not in options:
        raise ValueError("model_free: the laplacian basis needs n_eigenvectors")
    return GraphLaplacian(options.pop("n_eigenvectors"), rng=rng, scale=(lo, hi), **options)


def _quadratic_grid(transitions: Transitions, options: dict, rng: np.random.Generator,
                    control_box=None):
    _refuse_unknown(options, "quadratic_grid")
    lo, hi = data_box(transitions)
    nx = transitions.nx
    width, linear = options.pop("width", 1.0), options.pop("linear", True)
    state = GaussianGrid((lo[:nx], hi[:nx]), options.pop("points", 6), width, linear=linear)
    u_points = options.pop("u_points", None)
    if u_points is None and {"u_width", "u_linear"} & options.keys():
        raise ValueError("model_free: u_width and u_linear configure the u_points grid; "
                         "give u_points too")
    u_width, u_linear = options.pop("u_width", width), options.pop("u_linear", linear)
    control_state = (None if u_points is None
                     else GaussianGrid((lo[:nx], hi[:nx]), u_points, u_width, linear=u_linear))
    penalise = options.pop("penalise_trend", True)
    whiten = options.pop("whiten_controls", False)
    if not isinstance(whiten, bool):
        raise ValueError(f"model_free: whiten_controls must be true or false, got {whiten!r}")
    if "whiten_min_variance" in options and not whiten:
        raise ValueError("model_free: whiten_min_variance needs whiten_controls: true")
    ratio = options.pop("whiten_min_variance", 1e-3)
    if isinstance(ratio, bool) or not isinstance(ratio, (int, float)) or not 0 < ratio <= 1:
        raise ValueError(f"model_free: whiten_min_variance must be in (0, 1], got {ratio!r}")
    # u is mapped to [0, 1] over the control box: the ridge acts in these coordinates;
    # or whitened, when recorded channels mix the actuators (mfal.channels)
    scale = control_box if control_box is not None else (lo[nx:], hi[nx:])
    cmap = (control_whitening(transitions.u, min_variance_ratio=ratio).control_map
            if whiten else None)
    return QuadraticInControls(state, transitions.nu, control_scale=scale,
                               penalise_trend=penalise, control_state_basis=control_state,
                               control_map=cmap)


# basis name -> builder(transitions, basis options, rng); the box comes from the data
BASES = {"laplacian": _laplacian, "quadratic_grid": _quadratic_grid}
# the options each builder takes (check_options refuses others before there is data)
BASIS_OPTIONS = {
    "laplacian": tuple(set(inspect.signature(GraphLaplacian).parameters) - {"rng", "scale"}),
    "quadratic_grid": ("points", "width", "linear", "u_points", "u_width", "u_linear",
                       "penalise_trend", "whiten_controls", "whiten_min_variance"),
}


def check_options(options: dict, name: str = "model_free") -> None:
    """Refuse an unknown basis or option of :func:`model_free_oracle` before any data.

    Parameters
    ----------
    options : dict
        As :func:`model_free_oracle` takes them.
    name : str
        The settings key, for the message.

    Raises
    ------
    ValueError
        Naming the basis' and the oracle's options.
    """
    if not isinstance(options, dict):
        raise ValueError(f"{name}: expected a dict of options, got {options!r}")
    basis = options.get("basis", "laplacian")
    if basis not in BASES:
        raise ValueError(f"{name}.basis: unknown value basis {basis!r}; expected one of "
                         f"{sorted(BASES)}")
    _refuse_unknown(options, basis, name, {"basis", "action_candidates",
                                           "action_candidates_space", *ORACLE_KEYS})


def _refuse_unknown(options: dict, basis: str, name: str = "model_free",
                    others: set = frozenset()) -> None:
    """Refuse options that neither ``basis`` nor ``others`` take, naming them."""
    known = {*BASIS_OPTIONS[basis], *others}
    unknown = sorted(set(options) - known)
    if unknown:
        raise ValueError(f"{name}: unknown option(s) {unknown} for the {basis} basis; known: "
                         f"{sorted(known)}")


def model_free_oracle(transitions: Transitions, cost_basis: CostBasis, start_states: ArrayLike,
                      horizon: int, options: dict, rng: np.random.Generator,
                      holdout: Transitions | None = None,
                      control_box: tuple[ArrayLike, ArrayLike] | None = None) -> ModelFreeOracle:
    """A :class:`ModelFreeOracle` whose value basis and options come from ``options``.

    ``options["basis"]`` names the value basis (default ``"laplacian"``):

    - ``"laplacian"``: :class:`mfal.bases.GraphLaplacian` over ``(x, u)``
      (``n_eigenvectors``, ``k``, ``kernel_width``, ``reference``, ``constant``);
    - ``"quadratic_grid"``: :class:`mfal.product_basis.QuadraticInControls` over a
      :class:`mfal.product_basis.GaussianGrid` of states (``points``, ``width``,
      ``linear``, ``penalise_trend``; ``u_points``: a separate, e.g. coarser, grid
      for the terms that depend on ``u``, with its own ``u_width`` and ``u_linear``,
      by default those of the value grid), with a closed-form greedy step;
      ``whiten_controls: true`` builds its control monomials on the whitened
      recorded controls (:mod:`mfal.channels`; ``whiten_min_variance``, default
      1e-3; needs ``action_candidates``).  With the candidates picked in the
      ``"state-change"`` space and cost features that do not read ``u`` (the
      hitting basis), channel sets that mix the same actuators give the same fit.

    ``action_candidates: n`` makes the greedy step search ``n`` recorded actions
    (:func:`mfal.babbling.action_candidates`, chosen in ``action_candidates_space``)
    instead of the control box, without refinement.
    The remaining keys are the oracle's keyword options (``candidates``, ``refine``,
    ``ridge``, ``clip_values``, ...).  Boxes are read off the data.
    """
    opts = dict(options)
    name = opts.pop("basis", "laplacian")
    if name not in BASES:
        raise ValueError(f"basis: unknown value basis {name!r}; expected one of {sorted(BASES)}")
    oracle_kw = {k: opts.pop(k) for k in list(opts) if k in ORACLE_KEYS}
    n_actions = opts.pop("action_candidates", None)
    action_space = opts.pop("action_candidates_space", "action")
    if control_box is None:  # the recorded controls' range
        control_box = (transitions.u.min(axis=0), transitions.u.max(axis=0))
    if n_actions is not None:  # greedy over recorded actions instead of the box
        if "candidates" in oracle_kw:
            raise ValueError("model_free: give candidates or action_candidates, not both")
        oracle_kw["candidates"] = action_candidates(transitions, n_actions, rng,
                                                    space=action_space)
        oracle_kw["refine"] = 0  # a refinement would leave the recorded actions
    if opts.get("whiten_controls") is True and n_actions is None:
        # the box of raw channels holds combinations off the whitened plane, where the
        # greedy step would only extrapolate (and the fit would depend on the mixing again)
        raise ValueError("model_free: whiten_controls needs action_candidates (the greedy "
                         "step over recorded actions, not the box of channel ranges)")
    basis = BASES[name](transitions, opts, rng, control_box)
    return ModelFreeOracle(transitions, cost_basis, basis, start_states, horizon, control_box,
                           holdout=holdout, **oracle_kw)


class TDScore:
    """``(train, test) -> held-out TD error`` of the oracle at ``weights`` (cross-validation)."""

    def __init__(self, cost_basis: CostBasis, start_states: ArrayLike, horizon: int,
                 options: dict, rng: np.random.Generator, weights: ArrayLike):
        self.args = (cost_basis, start_states, horizon, options, rng)
        self.weights = np.asarray(weights, dtype=float)

    def __call__(self, train: Transitions, test: Transitions) -> float:
        """The held-out TD error on ``test`` of the oracle fitted on ``train``."""
        oracle = model_free_oracle(train, *self.args, holdout=test)
        oracle(self.weights)
        return float(oracle.last.diagnostics["td_error"])
