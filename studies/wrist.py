"""The simulation study of Section IV-A (Fig. 3): wrist demonstrations, MACCEPA transfer.

The expert is the wrist model (eqs. 14-16) planning under the true weights of
the hitting cost (17) from ``K = 5`` starts.  Methods learn ``w`` with MWAL:

- ``mb_correct``: model-based, the true wrist;
- ``mb_incorrect``: model-based, damping ``B'(u) = 1.5 B(u)``;
- ``mf``: model-free LSPIf/LSTDf on 600 auxiliary transitions (a scrambled Halton
  design over the ``(x, u)`` box), with a basis quadratic in the controls: a 6 x 6
  Gaussian grid of states for the value and a 4 x 3 one for the terms in ``u``
  (:class:`mfal.product_basis.QuadraticInControls`);
- ``mf_plan``: the same data and basis, with open-loop controls planned on LSTD's
  predicted paths in place of the greedy policy (:mod:`mfal.path_planning`, beyond the
  paper; docs/evidence.md);
- ``mf_laplacian``: the same with the paper's graph-Laplacian basis over ``(x, u)``
  (not run by default: it is less accurate and slower, see docs/evidence.md);
- ``exact``: no learning, the true weights (the "exact transfer" column).

Each learnt ``w`` then drives an ILQG plan on the true wrist (does it predict
the demonstrator?) and on MACCEPA (does the behaviour transfer?), scored under
the *true* weights, as in Fig. 3(a).

Task scaling: ``eps = 0.15 rad`` (the accuracy cost is quadratic within 8.6 deg
of the target), ``Z = 0.01``, ``w* = (0.5, 0.03, 0.47)``.  With the notes' ``eps =
0.01, Z = 0.005`` the accuracy term acts like an L1 penalty and one simplex
direction (``w1`` against ``w2, w3``) barely changes behaviour (range-normalised
``dv/dw`` singular values 0.43 and 0.005, notes.md).  That direction is where
model-free value errors move the learnt weights, and ``eps`` sets how much the
behaviour responds along it.  Measured over 50 trials (seed 0), with the 6 x 6 grid
for both parts of the MF basis, ridge 2e-2 and uniform draws (the default before
``u_points``; the default now errs by 0.063 +- 0.042 at ``eps = 0.15``):

- ``eps = 0.1``: MF-MWAL errs by 0.30 +- 0.22, ``w1`` systematically too high
  (mean weights (0.68, 0.03, 0.29)); MB-incorrect 0.62, missing by 15.2 deg
  against the expert's 3.6;
- ``eps = 0.15`` (default): MF 0.22 +- 0.19 (median 0.14, mean weights
  (0.55, 0.03, 0.42)); MB-incorrect 0.62, missing by 15.2 deg against 5.4;
- ``eps = 0.2``: MF 0.18 +- 0.13, unbiased on average (0.49, 0.03, 0.48), but
  MB-incorrect learns ``w1 = 0.93`` and misses by 7.1 deg against 6.8: its
  wrong trade-off then shows in effort (3x), not in the hit of Fig. 3(d).

Finite-difference estimates of the weak singular value are not reliable here:
they vary 10x with the step (0.07-1.5 for steps 0.01-0.04), since ``v(w)`` is
not smooth at that scale.

The model-based oracles start every ILQG solve cold (``mb_warm_start``), as the
expert's planner does: warm-started from the previous MWAL iterate, ILQG follows
a local branch of solutions, and at ``eps = 0.2`` MB-correct then stops
0.035-0.040 from ``w*`` at three of five true weights measured (cold: below 1e-4
at all five).
"""

from __future__ import annotations

import functools
import json
import warnings

import numpy as np
from numpy.typing import ArrayLike

from mfal import feature_expectations
from mfal.demonstrations import Demonstrations
from mfal.evaluation_check import evaluation_check
from mfal.model_based import ModelBasedOracle, expert_demonstrations, get_solver
from mfal.model_based_check import RolloutDiverged, greedy_policy_check
from mfal.model_free import ModelFreeOracle
from mfal.mwal import mwal
from mfal.product_basis import QuadraticInControls
from models.plant import Plant
from ocp import CostBasis, hitting_basis

from .auxiliary import DESIGNS, auxiliary_transitions
from .figures import wrist_figures
from .mf_setup import check_options, model_free_oracle
from .plants import (MACCEPA_ILQG_OPTIONS, maccepa, maccepa_starts, planned_behaviour,
                     wrist, wrist_starts)
from .records import mwal_record
from .runner import Study
from .wrist_table import _oracle_lines, table  # noqa: F401 (tests read _oracle_lines)

__all__ = ["STUDY", "SETTINGS", "basis_from", "model_free_setup", "oracle_check",
           "transfer_metrics"]

SETTINGS = {
    "target_deg": 30.0,
    "eps": 0.15,
    "Z": 0.01,
    "dt": 0.02,
    "horizon": 25,
    "starts_deg": [-20.0, -10.0, 0.0, 10.0, 20.0],
    "true_weights": [0.5, 0.03, 0.47],
    "incorrect_damping_scale": 1.5,
    "solver": "ilqg",
    "mb_warm_start": False,
    "maccepa_solver_options": {"ilqg": MACCEPA_ILQG_OPTIONS},
    # cycle_tol: the MF oracle's v(w) jumps where the greedy policy switches actions and
    # MWAL circles the jump (amplitude 1e-4 to 3e-3, 7 of 50 trials at the cap).  Stopping
    # there: 2 trials at the cap, median 23.5 iterations instead of 31, no weight error
    # moved by more than 0.003 (mean 0.063 either way)
    "mwal": {"max_iterations": 150, "tol": 1e-6, "cycle_tol": 1e-3},
    # auxiliary data: M (x, u) in this box, one step of the true wrist each; it covers the
    # expert's wind-up to q = -1.38 rad and the hit at 27 rad/s.  A scrambled Halton design
    # spreads them more evenly than independent draws: MF weight error 0.063 against 0.099
    # (50 trials; benchmarks/results/wrist_mf_structure.md, the headline rows)
    "auxiliary": {"samples": 600, "state_box": [[-1.6, -10.0], [1.0, 35.0]],
                  "design": "halton"},
    # a 6 x 6 state grid for the value part, a coarser 4 x 3 (q x qdot) one for the terms in
    # (u, u u^T), closed-form greedy step (benchmarks/results/wrist_mf_structure.md: weight
    # error 0.099 against 0.215 for 6 x 6 throughout with ridge 2e-2, 50 trials, uniform draws)
    "model_free": {"basis": "quadratic_grid", "points": 6, "u_points": [4, 3], "width": 1.0,
                   "ridge": 1e-2},
    # mf_plan: planning on LSTD's predicted paths; ridge 1e-5 for the prediction (20 trials per
    # w*: 0.017-0.025 against 0.050-0.086 at 1e-4, 0.026-0.035 at 1e-6). MWAL's steps clipped:
    # from w = 1/3 the plans trade accuracy for speed (as the optimum does), and MWAL ran to
    # (1, 0, 0) in 3 of 4 trials.  Warm calls (from the last call's plan) take at most 10
    # L-BFGS-B iterations per start: 20 trials at w*, weight error 0.0170 against 0.0174 with
    # every call to convergence, 39 MWAL iterations against 40, 2376 L-BFGS-B iterations per
    # run against 8779 (budget 5: 0.0166 but 70 MWAL iterations; 20: 0.0172, 4844; medians,
    # benchmarks/results/wrist_plan_budget.md)
    "model_free_plan": {"evaluation": "plan", "evaluation_ridge": 1e-5,
                        "plan_warm_iterations": 10, "mwal": {"max_log_step": 1.0}},
    # the paper's basis; a refinement round costs 10x per call for no accuracy
    "model_free_laplacian": {"basis": "laplacian", "n_eigenvectors": 60, "k": 30,
                             "kernel_width": 0.6, "reference": 125, "constant": True,
                             "candidates": 11, "refine": 0},
}


def basis_from(settings: dict) -> CostBasis:
    """The hitting basis (17) of the study's task scaling."""
    return hitting_basis(np.deg2rad(settings["target_deg"]), settings["Z"], settings["eps"])


def design(settings: dict) -> str:
    """The auxiliary data's design; an ``auxiliary`` override without one keeps the study's."""
    return settings["auxiliary"].get("design", SETTINGS["auxiliary"]["design"])


def check_settings(settings: dict) -> None:
    """Refuse an unknown auxiliary design, a ``model_free_plan`` that does not plan, or an
    unknown model-free option, before any trial runs."""
    if not isinstance(settings.get("auxiliary"), dict):
        raise ValueError(f"auxiliary: expected a dict (samples, state_box, design), "
                         f"got {settings.get('auxiliary')!r}")
    if design(settings) not in DESIGNS:
        raise ValueError(f"auxiliary.design: must be one of {', '.join(DESIGNS)}, "
                         f"got {design(settings)!r}")
    plan = settings.get("model_free_plan")
    # without evaluation "plan", mf_plan would be mf
    if not isinstance(plan, dict) or plan.get("evaluation") != "plan":
        raise ValueError(f"model_free_plan: expected a dict with evaluation 'plan', "
                         f"got {plan!r}")
    check_options(settings["model_free"])
    # mf_plan's options are model_free's with model_free_plan's merged in
    check_options({**settings["model_free"], **{k: v for k, v in plan.items() if k != "mwal"}},
                  "model_free_plan")
    check_options(settings["model_free_laplacian"], "model_free_laplacian")


@functools.lru_cache(maxsize=4)
def demonstrations(settings_json: str) -> tuple[Demonstrations, np.ndarray]:
    """The expert's demonstrations and feature expectations (cached per process)."""
    s = json.loads(settings_json)
    basis = basis_from(s)
    demos = expert_demonstrations(wrist(), basis, s["true_weights"], wrist_starts(s),
                                  s["dt"], s["horizon"], solver=s["solver"])
    return demos, feature_expectations(demos, basis)


def transfer_metrics(settings: dict, weights: ArrayLike) -> tuple[dict, dict]:
    """Plan with ``weights`` on the wrist and on MACCEPA; score under the true weights.

    Returns metrics (``cost_human``, ``hit_error_human`` [deg], ``impact_velocity_human``
    [rad/s], ``effort_human``, and the same for ``maccepa``) and the planned angle
    trajectories (deg) for the figures.
    """
    basis, solve = basis_from(settings), get_solver(settings["solver"])
    maccepa_opts = settings.get("maccepa_solver_options", {}).get(settings["solver"], {})
    metrics, plans = {}, {}
    for name, plant, starts, opts in (
            ("human", wrist(), wrist_starts(settings), {}),
            ("maccepa", maccepa(), maccepa_starts(settings), maccepa_opts)):
        m, plans[name] = planned_behaviour(plant, basis, weights, starts, settings["dt"],
                                           settings["horizon"], solve, opts,
                                           settings["true_weights"], settings["target_deg"], name)
        metrics.update(m)
    return metrics, plans


def _learnt(settings: dict, oracle, extra: dict | None = None, mwal_options=None) -> dict:
    _, ve = demonstrations(json.dumps(settings, sort_keys=True))
    basis = basis_from(settings)
    result = mwal(oracle, ve, ranges=basis.scales, true_weights=settings["true_weights"],
                  **{**settings["mwal"], **(mwal_options or {})})
    metrics, plans = transfer_metrics(settings, result.weights)
    learnt, curves = mwal_record(result, settings["true_weights"])
    metrics.update(learnt, **(extra or {}))
    return {"metrics": metrics, "curves": {**curves, "plans": plans}}


def _model_based(settings: dict, damping_scale: float) -> dict:
    demos, _ = demonstrations(json.dumps(settings, sort_keys=True))
    oracle = ModelBasedOracle(wrist(damping_scale), basis_from(settings),
                              demos.start_states, settings["dt"], settings["horizon"],
                              solver=settings["solver"],
                              warm_start=settings.get("mb_warm_start", False))
    return _learnt(settings, oracle, {"solver_failures": oracle.failures})


def mb_correct(settings: dict, rng: np.random.Generator) -> dict:
    """Model-based MWAL on the true wrist."""
    return _model_based(settings, 1.0)


def mb_incorrect(settings: dict, rng: np.random.Generator) -> dict:
    """Model-based MWAL on the wrist with overestimated damping."""
    return _model_based(settings, settings["incorrect_damping_scale"])


def model_free_setup(settings: dict, rng: np.random.Generator,
                     options: dict) -> tuple[ModelFreeOracle, Plant]:
    """A trial's auxiliary transitions on the true wrist and the model-free oracle on them
    (``options``: the ``model_free`` settings); returns ``(oracle, plant)``."""
    demos, _ = demonstrations(json.dumps(settings, sort_keys=True))
    aux = settings["auxiliary"]
    plant = wrist()
    data = auxiliary_transitions(plant, settings["dt"], aux["samples"], rng,
                                 state_box=aux["state_box"], design=design(settings))
    oracle = model_free_oracle(data, basis_from(settings), demos.start_states,
                               settings["horizon"], options, rng,
                               control_box=plant.control_bounds)
    return oracle, plant


def _model_free(settings: dict, rng: np.random.Generator, options: dict) -> dict:
    options = dict(options)
    mwal_options = options.pop("mwal", None)
    oracle, plant = model_free_setup(settings, rng, options)
    out = _learnt(settings, oracle, mwal_options=mwal_options)
    if oracle.planner is not None:
        out["metrics"].update(plan_failures=float(oracle.plan_failures),
                              plan_budget_stops=float(oracle.plan_budget_stops))
    try:
        out["metrics"].update(oracle_check(settings, oracle, plant), oracle_check_failed=0.0)
    except RolloutDiverged as err:  # a finding of the diagnostic: the learnt weights count
        warnings.warn(f"wrist study: the oracle check at w* failed ({err})", stacklevel=2)
        out["metrics"]["oracle_check_failed"] = 1.0
    return out


def oracle_check(settings: dict, oracle: ModelFreeOracle, plant: Plant) -> dict:
    """Issue 6's diagnostic at ``w*``, after learning (simulation only: it rolls out on the
    true wrist, so nothing learnt depends on it).

    Signed, range-normalised per feature: ``value_error_features`` is the oracle's ``v(w*)``
    against the expert's values, split into LSTDf's ``evaluation_error`` against a rollout of
    its own greedy policy and that policy's ``policy_gap`` to the expert;
    ``value_error_true_weights`` is the first's mean absolute value (the issue's measure);
    ``lstd_minus_path`` estimates ``evaluation_error`` from the data alone
    (:func:`mfal.evaluation_check.evaluation_check`), with the grid basis only: with the graph
    Laplacian the predicted path errs as much as LSTDf (``mf_laplacian``, 0.17 in velocity).
    """
    _, ve = demonstrations(json.dumps(settings, sort_keys=True))
    check = greedy_policy_check(oracle, plant, settings["true_weights"], expert_values=ve)
    signed = check.evaluation_error + check.policy_gap
    out = {"value_error_true_weights": float(np.mean(np.abs(signed))),
           "value_error_features": signed.tolist(),
           "evaluation_error": check.evaluation_error.tolist(),
           "policy_gap": check.policy_gap.tolist()}
    # the same error estimated without the wrist, as recordings would allow: where the path
    # was measured accurate (the grid basis), and with one fit (not cross_fit)
    if (isinstance(oracle.value_basis, QuadraticInControls) and not oracle.lspi.cross_fit
            and oracle.evaluation == "lstd"):
        estimate = evaluation_check(oracle, settings["true_weights"])
        out["lstd_minus_path"] = estimate.difference.tolist()
    return out


def mf(settings: dict, rng: np.random.Generator) -> dict:
    """Model-free MWAL, basis quadratic in u over a state grid (auxiliary data redrawn per
    trial)."""
    return _model_free(settings, rng, settings["model_free"])


def mf_plan(settings: dict, rng: np.random.Generator) -> dict:
    """Model-free MWAL as ``mf`` on the same data, with open-loop controls planned on LSTD's
    predicted paths instead of the greedy policy (``evaluation="plan"``)."""
    return _model_free(settings, rng, {**settings["model_free"], **settings["model_free_plan"]})


def mf_laplacian(settings: dict, rng: np.random.Generator) -> dict:
    """Model-free MWAL with the paper's graph-Laplacian basis (data and nodes redrawn per trial)."""
    return _model_free(settings, rng, settings["model_free_laplacian"])


def exact(settings: dict, rng: np.random.Generator) -> dict:
    """Exact transfer: plan with the true weights."""
    metrics, plans = transfer_metrics(settings, settings["true_weights"])
    metrics.update(weights=list(settings["true_weights"]), weight_error=0.0, iterations=0)
    return {"metrics": metrics, "curves": {"plans": plans}}


STUDY = Study(
    name="wrist",
    settings=SETTINGS,
    methods={"exact": exact, "mb_correct": mb_correct, "mb_incorrect": mb_incorrect, "mf": mf,
             "mf_plan": mf_plan, "mf_laplacian": mf_laplacian},
    default_methods=("exact", "mb_correct", "mb_incorrect", "mf", "mf_plan"),
    table=table,
    seed_independent=("exact", "mb_correct", "mb_incorrect"),
    figures=wrist_figures,
    check=check_settings,
)
