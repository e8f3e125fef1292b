"""Cost weights learnt from recording files: Section IV-B's pipeline on a user's data.

``mfal learn DIR`` and :func:`learn_from_recordings` run what the sensor study
(:mod:`studies.sensors`) runs on its simulated files, on any folder of recordings in the
format of ``docs/recordings.md``:

1. the demonstrations: zero-phase Butterworth smoothing, impact alignment, trimming to
   ``duration``, resampling to ``dt`` and averaging per start label
   (:func:`mfal.preprocessing.demonstrations_from_recordings`), then their feature
   expectations (eq. 5);
2. the babbling: transitions at ``dt``, subsampled to ``n_train`` + ``n_test`` points
   with the paper's TD-error cross-validation (:func:`validated_subsample`);
3. model-free MWAL (Algorithms 2-3) on the chosen EMG channels;
4. optionally (:func:`maccepa_transfer`), ILQG plans on MACCEPA under the learnt weights.

The learner sees the recordings and the cost basis only, never a model of the human.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike

from mfal import feature_expectations
from mfal.babbling import (METHODS, SPACES, subsample_with_validation,
                           transitions_from_recordings)
from mfal.demonstrations import Demonstrations, Transitions, check_real, check_whole
from mfal.model_based import get_solver
from mfal.mwal import MWALResult, mwal
from mfal.preprocessing import demonstrations_from_recordings
from mfal.recordings import Recording
from ocp import CostBasis, hitting_basis

from .mf_setup import TDScore, check_options, model_free_oracle
from .plants import MACCEPA_ILQG_OPTIONS, maccepa, planned_behaviour
from .recordings_sim import ExperimentSettings
from .settings import check_mwal_options, merge_settings

__all__ = ["SETTINGS", "LearntWeights", "Subsample", "check_settings", "cost_basis",
           "learn_from_recordings", "maccepa_transfer", "validated_subsample"]

_TASK = ExperimentSettings()  # the simulated experiment is Section IV-B's task
# the hitting task of Section IV-B: target angle [deg], movement time before the impact T
# [s], control period [s], and the cost basis' effort scale Z and quadratic zone eps [rad]
TASK = {"target_deg": _TASK.target_deg, "duration": _TASK.duration, "dt": _TASK.dt,
        "Z": _TASK.Z, "eps": _TASK.eps}

LEARNER = {
    "n_train": 900,
    "n_test": 200,
    # subsampled in (x, xdot change), the same transitions for every channel combination
    "subsample_space": "state-change",
    # stratified over grid cells; "kdtree" (Poisson-disc thinning) does no better
    # (benchmarks/results/sensors.md: pairs 0.162 from all three channels against 0.164)
    "subsample_method": "grid",
    "cross_validation": {"threshold": 0.05, "max_retries": 5},
    # benchmarks/results/sensors.md: a 14 x 5 state grid (the babbling spans +-90 deg, the
    # accuracy cost's quadratic zone is 6 deg) times (1, u, u u^T), the greedy step over 64
    # recorded actions (of transitions picked in the state-change space, so the same
    # actions for every combination) instead of the box of channel ranges; the control terms
    # on whitened channels (mfal.channels), so that a fit does not depend on how a channel set
    # mixes the two muscles (3 trials: pairs 0.061 from all three channels against 0.164)
    "model_free": {"basis": "quadratic_grid", "points": [14, 5], "width": 1.0, "ridge": 2e-2,
                   "action_candidates": 64, "action_candidates_space": "state-change",
                   "whiten_controls": True},
    # cycle_tol as in the wrist study (studies/wrist.py): MWAL circles jumps of v(w)
    "mwal": {"max_iterations": 150, "tol": 1e-6, "cycle_tol": 1e-3},
    "solver": "ilqg",
    "maccepa_solver_options": {"ilqg": MACCEPA_ILQG_OPTIONS},
}

# mfal learn's learner is the sensor study's with its greedy step held near the recorded
# (x, u) (support_radius, in the basis' scaled units): over 8 simulated experiments it errs
# by 0.28 / 0.24 / 0.27 from the true weights with channels (u1, u2, u3) / (u1, u2) /
# (u2, u3), against 0.55 / 0.52 / 0.55 without (docs/evidence.md).
# The sensor study keeps it off: it moves the channel sets apart (Table II's pattern)
SETTINGS = {**TASK, **LEARNER, "model_free": {**LEARNER["model_free"], "support_radius": 0.15}}


@dataclass
class Subsample:
    """The cross-validated subsample of the babbling transitions (the paper's 900 + 200).

    Attributes
    ----------
    train_index, test_index : arrays of int
        Rows of the transitions for the fit and for the held-out TD error.
    retries : int
        Resamplings after the first draw.
    accepted : bool
        Whether the held-out TD error fell below the threshold (else the best attempt).
    score : float
        Its held-out relative TD error.
    """

    train_index: np.ndarray
    test_index: np.ndarray
    retries: int
    accepted: bool
    score: float


@dataclass
class LearntWeights:
    """Outcome of :func:`learn_from_recordings`.

    Attributes
    ----------
    weights : array (n,)
        The learnt cost weights, on the simplex, in the order of ``features``.
    features : tuple of str
        The cost basis' feature names (the hitting task's: accuracy, velocity, effort).
    channels : tuple of str
    mwal : MWALResult
    expert_values : array (n,)
        The demonstrations' feature expectations.
    demonstrations : Demonstrations
        The ``K`` mean demonstrations, one per start label.
    labels : list of str
        Their start labels.
    transitions : int
        Babbling transitions extracted, before the subsample.
    subsample : Subsample
    td_error : float
        The oracle's held-out relative TD error at equal weights, on these channels.
    """

    weights: np.ndarray
    features: tuple
    channels: tuple
    mwal: MWALResult
    expert_values: np.ndarray
    demonstrations: Demonstrations
    labels: list
    transitions: int
    subsample: Subsample
    td_error: float

    def summary(self) -> dict:
        """The result as plain JSON types (``mfal learn --out``)."""
        return {"weights": self.weights.tolist(), "features": list(self.features),
                "channels": list(self.channels),
                "mwal": {"iterations": self.mwal.iterations, "status": self.mwal.status,
                         "converged": self.mwal.converged,
                         "on_boundary": self.mwal.on_boundary, "message": self.mwal.message,
                         "values": self.mwal.values.tolist()},
                "expert_values": self.expert_values.tolist(),
                "demonstrations": {"labels": list(self.labels),
                                   "start_states": self.demonstrations.start_states.tolist()},
                "transitions": self.transitions,
                "subsample": {"train": len(self.subsample.train_index),
                              "test": len(self.subsample.test_index),
                              "retries": self.subsample.retries,
                              "accepted": self.subsample.accepted,
                              "td_error": self.subsample.score},
                "td_error": self.td_error}


def check_settings(settings: dict) -> None:
    """Refuse pipeline settings that would fail inside the learner, naming the key.

    Parameters
    ----------
    settings : dict
        :data:`SETTINGS` with overrides merged in.

    Raises
    ------
    ValueError
        For unknown ``mwal`` or ``cross_validation`` options, a non-positive or
        non-integer ``n_train``, ``n_test`` or ``max_retries``, a threshold that is not a
        finite number, an unknown subsample space or method, or solver.
    """
    for key in ("mwal", "cross_validation", "model_free", "maccepa_solver_options"):
        if not isinstance(settings.get(key), dict):
            raise ValueError(f"{key}: expected a dict, got {settings.get(key)!r}")
    check_mwal_options({"mwal": settings["mwal"]}, reserved=("ranges",))  # ranges: the basis'
    cv = settings["cross_validation"]
    if set(cv) != {"threshold", "max_retries"}:
        raise ValueError(f"cross_validation: expected the keys threshold and max_retries, "
                         f"got {sorted(cv)}")
    for name, value, floor in (("n_train", settings["n_train"], 1),
                               ("n_test", settings["n_test"], 1),
                               ("cross_validation.max_retries", cv["max_retries"], 0)):
        check_whole(name, value, floor)
    # a negative threshold is allowed: every attempt then fails, and the best one is kept
    check_real("cross_validation.threshold", cv["threshold"],
               need="must be a finite number (a relative TD error)")
    if settings["subsample_space"] not in SPACES:
        raise ValueError(f"subsample_space: must be one of {', '.join(SPACES)}, "
                         f"got {settings['subsample_space']!r}")
    if settings["subsample_method"] not in METHODS:
        raise ValueError(f"subsample_method: must be {' or '.join(map(repr, METHODS))}, "
                         f"got {settings['subsample_method']!r}")
    get_solver(settings["solver"])
    check_options(settings["model_free"])


def cost_basis(settings: dict) -> CostBasis:
    """The hitting task's cost basis (eq. 17).

    Parameters
    ----------
    settings : dict
        With ``target_deg`` [deg], ``Z`` (the effort scale) and ``eps`` [rad] (the
        quadratic zone of the epsilon-absolute value).

    Returns
    -------
    CostBasis
        Accuracy, impact velocity, effort.
    """
    return hitting_basis(np.deg2rad(settings["target_deg"]), settings["Z"], settings["eps"])


def validated_subsample(demonstrations: Demonstrations, transitions: Transitions,
                        settings: dict, rng: np.random.Generator,
                        basis: CostBasis | None = None) -> Subsample:
    """``n_train`` + ``n_test`` transitions whose held-out TD error passes the threshold.

    The score is LSPIf's relative TD error at equal weights on the test points
    (:class:`studies.mf_setup.TDScore`); above ``cross_validation.threshold`` the
    subsample is drawn again, up to ``max_retries`` times (the paper's procedure).

    Parameters
    ----------
    demonstrations : Demonstrations
        Their start states and horizon are the oracle's.
    transitions : Transitions
        Every babbling transition.
    settings : dict
        :data:`SETTINGS`, merged.
    rng : numpy Generator
        For the subsample and the greedy step's recorded actions of each fit.
    basis : CostBasis, optional
        Default the hitting task's (:func:`cost_basis`).

    Returns
    -------
    Subsample
    """
    basis = cost_basis(settings) if basis is None else basis
    score = TDScore(basis, demonstrations.start_states, demonstrations.horizon,
                    settings["model_free"], rng, np.ones(basis.size) / basis.size)
    cv = settings["cross_validation"]
    sub = subsample_with_validation(transitions, settings["n_train"], settings["n_test"],
                                    score, cv["threshold"], cv["max_retries"], rng,
                                    space=settings["subsample_space"],
                                    method=settings["subsample_method"])
    return Subsample(sub.train_index, sub.test_index, sub.retries, sub.accepted, sub.score)


def learn_from_recordings(demonstrations: Sequence[Recording], babbling: Sequence[Recording],
                          channels: Sequence[str], settings: dict | None = None,
                          rng: np.random.Generator | None = None, *,
                          subsample: Subsample | None = None,
                          true_weights: ArrayLike | None = None,
                          basis: CostBasis | None = None) -> LearntWeights:
    """Model-free MWAL on recorded demonstrations and babbling, with EMG ``channels`` as ``u``.

    Parameters
    ----------
    demonstrations, babbling : sequences of Recording
        From :func:`mfal.recordings.load_recordings` (``kind="demonstration"`` and
        ``"babbling"``).
    channels : sequence of str
        The EMG channels that form the control, in this order.
    settings : dict, optional
        Overrides of :data:`SETTINGS`, merged as a study's
        (:func:`studies.settings.merge_settings`).
    rng : numpy Generator, optional
        For the greedy step's recorded actions (default ``default_rng(0)``); the
        subsample draws from a generator seeded by it.
    subsample : Subsample, optional
        A subsample chosen already (the sensor study picks one per trial, with all
        channels, so that every channel set learns from the same transitions).
    true_weights : array, optional
        Known only in simulation: MWAL then records its weight error per iteration.
    basis : CostBasis, optional
        The features the cost is learnt over; default the hitting task's
        (:func:`cost_basis` of the settings).  Any basis of ``x = (q, qdot)`` and the
        channels ``u`` will do.

    Returns
    -------
    LearntWeights

    Raises
    ------
    ValueError
        For bad settings, recordings without a demonstration or babbling trial, missing
        channels, trials too short for ``duration``, a ``dt`` shorter than the sample
        period, or fewer transitions than ``n_train + n_test``
        (:func:`mfal.babbling.split_train_test`).
    """
    s = merge_settings(SETTINGS, settings)
    check_settings(s)
    rng = np.random.default_rng(0) if rng is None else rng
    channels = tuple(channels)
    basis, dt = cost_basis(s) if basis is None else basis, s["dt"]
    if not isinstance(basis, CostBasis):
        raise TypeError(f"basis: expected a CostBasis, got {type(basis).__name__}")
    demos, labels = demonstrations_from_recordings(
        demonstrations, channels, dt, s["duration"], np.deg2rad(s["target_deg"]),
        return_labels=True)
    ve = feature_expectations(demos, basis)
    period = max(1.0 / r.sample_rate for r in (*demonstrations, *babbling))
    if dt < period * (1 - 1e-9):  # a control period between samples holds no measurement
        raise ValueError(f"dt: {dt:g} s is shorter than the recordings' sample period "
                         f"{period:g} s")
    data = transitions_from_recordings(babbling, channels, dt)
    if subsample is None:
        subsample = validated_subsample(demos, data, s,
                                        np.random.default_rng(rng.integers(2**63)), basis)
    oracle = model_free_oracle(data.subset(subsample.train_index), basis, demos.start_states,
                               demos.horizon, s["model_free"], rng,
                               holdout=data.subset(subsample.test_index))
    oracle(np.ones(basis.size) / basis.size)  # this channel set's held-out TD error
    td_error = float(oracle.last.diagnostics["td_error"])
    result = mwal(oracle, ve, ranges=basis.scales, true_weights=true_weights, **s["mwal"])
    return LearntWeights(result.weights, basis.names, channels, result, ve, demos, list(labels),
                         len(data.x), subsample, td_error)


def maccepa_transfer(settings: dict, weights: ArrayLike, starts_deg: ArrayLike,
                     cost_weights: ArrayLike) -> tuple[dict, np.ndarray]:
    """Plans of MACCEPA under ``weights`` of the hitting task's basis, from rest at
    ``starts_deg`` (Fig. 4d).

    Parameters
    ----------
    settings : dict
        Overrides of :data:`SETTINGS` (the task, ``solver`` and
        ``maccepa_solver_options``); other keys, such as a study's, are ignored.
    weights : array (3,)
        The cost weights planned under.
    starts_deg : array (K,)
        Start angles [deg], at rest, within MACCEPA's servo range.
    cost_weights : array (3,)
        The weights ``cost_maccepa`` is scored under (the true ones, where known).

    Returns
    -------
    metrics : dict
        :func:`studies.plants.planned_behaviour`'s hit error [deg], impact velocity
        [rad/s], effort, ``cost_maccepa`` and ``plans_converged_maccepa``.
    angles : array (K, N + 1)
        The planned joint angles [deg].
    """
    s = merge_settings(SETTINGS, {k: v for k, v in settings.items() if k in SETTINGS})
    starts = np.array([[np.deg2rad(q), 0.0, np.deg2rad(q), 0.0, 0.0, 0.0]
                       for q in np.atleast_1d(np.asarray(starts_deg, dtype=float))])
    return planned_behaviour(maccepa(), cost_basis(s), weights, starts, s["dt"],
                             round(s["duration"] / s["dt"]), get_solver(s["solver"]),
                             s["maccepa_solver_options"].get(s["solver"], {}), cost_weights,
                             s["target_deg"], "maccepa")
