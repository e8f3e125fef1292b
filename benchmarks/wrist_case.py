"""The wrist hitting task of the study (task scaling of studies/wrist.py) for model-free benchmarks.

Expert: DMS on the true wrist under ``w* = (0.5, 0.03, 0.47)``, ``eps = 0.15``,
``Z = 0.01`` (the study's; ``EPS`` below), ``dt = 0.02``, 25 steps, starts -20..20 deg at rest.
Ground truth for the oracle (simulation only) comes from rolling its greedy policy out on the
true wrist, and from DMS optima.
"""

from __future__ import annotations

import functools
import json
import os

import numpy as np

from mfal.bases import GraphLaplacian
from mfal.model_free import ModelFreeOracle
from mfal.mwal import MWALResult, mwal
from mfal.product_basis import GaussianGrid, QuadraticInControls
from models import wrist
from ocp import OCP, hitting_basis, solve_dms
from studies import wrist as study
from studies.auxiliary import auxiliary_transitions
from studies.mf_setup import model_free_oracle
from studies.runner import trial_seed

W_STAR = np.array([0.5, 0.03, 0.47])
RANGES = np.array([0.5, 30.0, 1.0])       # per-feature range for normalised errors
DT, HORIZON = 0.02, 25
STARTS = np.array([[np.deg2rad(q), 0.0] for q in (-20, -10, 0, 10, 20)])
# covers the demonstrations (q in [-1.46, 0.41] rad: the expert winds back to -84 deg before
# the hit; qdot in [-5.0, 27.3] rad/s) with a margin
STATE_BOX = ([-1.6, -8.0], [0.9, 32.0])
U_BOX = ([0.0, 0.0], [1.0, 1.0])
# studies/wrist.py's task scaling by default; MFAL_WRIST_EPS=0.1 gives the scaling the study
# used before 2026-12-13, at which results/wrist_value_accuracy.md was measured
EPS = float(os.environ.get("MFAL_WRIST_EPS", 0.15))
BASIS = hitting_basis(np.deg2rad(30.0), 0.01, EPS)
PLANT = wrist()


@functools.lru_cache(maxsize=32)
def optimal_values(weights: tuple = tuple(W_STAR), dt: float = DT, horizon: int = HORIZON):
    """Mean feature vector of the DMS optima on the true wrist (the ``v*`` of Table I)."""
    xi = [solve_dms(OCP(PLANT, BASIS, np.array(weights), x0, dt, horizon)).features
          for x0 in STARTS]
    return np.mean(xi, axis=0)


def expert_trajectories(weights=W_STAR, dt: float = DT, horizon: int = HORIZON):
    res = [solve_dms(OCP(PLANT, BASIS, np.asarray(weights), x0, dt, horizon)) for x0 in STARTS]
    return np.stack([r.x for r in res]), np.stack([r.u for r in res])


def transitions(samples: int, rng, state_box=STATE_BOX, dt: float = DT, design: str = "uniform"):
    return auxiliary_transitions(PLANT, dt, samples, rng, state_box=state_box, control_box=U_BOX,
                                 design=design)


def laplacian(rng, n_eigenvectors=30, k=10, kernel_width=0.5, reference=125,
              state_box=STATE_BOX, constant=True):
    scale = (np.r_[state_box[0], U_BOX[0]], np.r_[state_box[1], U_BOX[1]])
    return GraphLaplacian(n_eigenvectors, k, kernel_width, reference=reference, rng=rng,
                          scale=scale, constant=constant)


def quadratic_grid(points=6, width=1.0, state_box=STATE_BOX, penalise_trend=True,
                   u_points=None):
    """Gaussian grid over the state box (x) (1, u, u u^T), as in the wrist study; ``u_points``
    gives the terms in ``u`` a grid of their own (the study's default: 4 x 3)."""
    control = None if u_points is None else GaussianGrid(state_box, u_points, width)
    return QuadraticInControls(GaussianGrid(state_box, points, width), 2, control_scale=U_BOX,
                               penalise_trend=penalise_trend, control_state_basis=control)


def value_basis(rng, options: dict, state_box=STATE_BOX):
    """The benchmarks' bases by options: ``{"basis": "grid", ...}`` or Laplacian options."""
    opts = dict(options)
    if opts.pop("basis", None) == "grid":
        return quadratic_grid(state_box=state_box, **opts)
    return laplacian(rng, state_box=state_box, **opts)


def oracle(samples=600, seed=0, horizon=HORIZON, dt=DT, basis_options=None, **options):
    rng = np.random.default_rng(seed)
    data = transitions(samples, rng, dt=dt)
    basis = laplacian(rng, **(basis_options or {}))
    return ModelFreeOracle(data, BASIS, basis, STARTS, horizon, U_BOX, **options)


def rollout_values(orc: ModelFreeOracle, dt: float = DT, basis=BASIS,
                   starts=STARTS) -> np.ndarray:
    """Monte Carlo (deterministic) value of the oracle's last greedy policy on the true wrist,
    from ``starts`` under the cost ``basis``."""
    step = PLANT.discretize(dt).map(len(starts))
    x = np.array(starts, float)
    xs, us = [x], []
    for t in range(orc.horizon):
        u = orc.action(t, x)
        x = np.asarray(step(x.T, u.T)).T
        xs.append(x)
        us.append(u)
    return basis.evaluate(np.stack(xs, 1), np.stack(us, 1), dt).mean(axis=0)


@functools.lru_cache(maxsize=1)
def study_case():
    """``mfal study wrist``'s settings, demonstrations, expert values and cost basis."""
    S = study.SETTINGS
    demos, ve = study.demonstrations(json.dumps(S, sort_keys=True))
    return S, demos, ve, study.basis_from(S)


# the study's MF options before u_points and the Halton design (2026-12-14), which
# wrist_mf_samples and wrist_policy_bottleneck were measured with
STUDY_MF_BEFORE = {"basis": "quadratic_grid", "points": 6, "width": 1.0, "ridge": 2e-2}


def study_trial(trial: int, samples: int | None = None, model_free: dict | None = None,
                design: str = "uniform"):
    """Trial ``trial`` of the study's MF method (seed 0): ``(plant, data, oracle)``.

    ``samples`` and ``model_free`` replace the study's M and oracle options.  ``design``
    stays "uniform", the design the results that use this were measured with; the study's
    default is now "halton" (``study.SETTINGS["auxiliary"]["design"]``).
    """
    S, demos, _, basis = study_case()
    rng = np.random.default_rng(trial_seed(0, trial))
    plant, aux = wrist(), S["auxiliary"]
    data = auxiliary_transitions(plant, S["dt"], samples or aux["samples"], rng,
                                 state_box=aux["state_box"], design=design)
    oracle = model_free_oracle(data, basis, demos.start_states, S["horizon"],
                               model_free or S["model_free"], rng,
                               control_box=plant.control_bounds)
    return plant, data, oracle


# the study's MWAL options before its cycle_tol stop (2026-12-17), which the results of
# wrist_mf_samples and wrist_policy_bottleneck were measured with
STUDY_MWAL_BEFORE = {"max_iterations": 150, "tol": 1e-6}


def study_mwal(oracle) -> MWALResult:
    """The study's MWAL run against the expert with ``oracle`` (options as measured:
    ``STUDY_MWAL_BEFORE``)."""
    S, _, ve, basis = study_case()
    return mwal(oracle, ve, ranges=basis.scales, true_weights=S["true_weights"],
                **STUDY_MWAL_BEFORE)
