"""The sensor-placement study of Section IV-B (Table II, Fig. 4d), on simulated recordings.

Each trial simulates the experiment (the wrist under the true weights, 500 Hz,
3 hits from each of 5 starts, 15,000 babbling samples, three casually placed
EMG channels: ``u1`` mostly the flexor, ``u2`` mostly the extensor, ``u3`` a
mixture), writes it in the recording format, and loads it back through the
loader.  Then, for each channel combination, the paper's pipeline runs:
Butterworth smoothing, impact alignment and averaging (``K = 5`` demonstrations),
babbling transitions subsampled to 900 training and 200 test points with
TD-error cross-validation (once per trial, with all three channels, so that every
combination learns from the same transitions), model-free MWAL on the whitened
channels (:mod:`mfal.channels`: the fit does not depend on how a channel set mixes
the muscles), and an ILQG plan on MACCEPA under the learnt weights (hit error,
impact velocity, effort).
"""

from __future__ import annotations

import functools
import json
import tempfile
from itertools import combinations

import numpy as np

from mfal.babbling import transitions_from_recordings
from mfal.preprocessing import demonstrations_from_recordings
from mfal.recordings import load_recordings

from .figures import sensor_figures
from .learn import (LEARNER, TASK, Subsample, learn_from_recordings, maccepa_transfer,
                    validated_subsample)
from .learn import SETTINGS as LEARN_SETTINGS
from .learn import check_settings as check_pipeline
from .recordings_sim import ExperimentSettings, SensorModel, write_simulated_recordings
from .records import capped_runs, edge_runs, mwal_record, trials_text
from .runner import Study

__all__ = ["STUDY", "SETTINGS", "COMBINATIONS", "table_two_deviations",
           "table_two_standard_errors"]

CHANNELS = ("u1", "u2", "u3")
COMBINATIONS = {"+".join(c): c for n in (1, 2, 3) for c in combinations(CHANNELS, n)}

# the task and the learner's pipeline are studies.learn's (what `mfal learn` runs on a
# user's files); the rest configures the simulated experiment
SETTINGS = {
    "true_weights": list(ExperimentSettings().weights),
    **{k: TASK[k] for k in ("target_deg", "duration", "dt", "Z", "eps")},
    "starts_deg": list(ExperimentSettings().starts_deg),
    # babbling drives the muscles mostly reciprocally, as back-and-forth movement does: with
    # independent drives the wrist rarely moves as fast as a hit (ExperimentSettings)
    "babbling": {"anticorrelation": 0.95, "gain": 8.0},
    # the simulated sensors: SensorModel fields (mixing, gains, offsets, noise_std) that
    # replace its defaults (u1 mostly flexor, u2 mostly extensor, u3 a mixture)
    "sensor": {},
    **LEARNER,
}

PAPER = {"u1+u2": "0.49 ± 0.03, 0.01 ± 0.02, 0.50 ± 0.03",
         "u2+u3": "0.49 ± 0.04, 0.01 ± 0.02, 0.50 ± 0.04",
         "u1+u3": "0.49 ± 0.03, 0.01 ± 0.01, 0.51 ± 0.04",
         "u1+u2+u3": "0.49 ± 0.02, 0.01 ± 0.02, 0.50 ± 0.03",
         "u1": "0.59 ± 0.20, 0.15 ± 0.27, 0.26 ± 0.12",
         "u2": "0.58 ± 0.25, 0.23 ± 0.30, 0.20 ± 0.12",
         "u3": "0.51 ± 0.01, 0.02 ± 0.02, 0.47 ± 0.04"}


@functools.lru_cache(maxsize=2)
def _recordings(seed: int, settings_key: tuple):
    """Simulate, write to files and load back through the loader (cached per trial)."""
    s = dict(settings_key)
    babbling = {f"babbling_{k}": v for k, v in s["babbling"]}
    exp = ExperimentSettings(weights=tuple(s["true_weights"]), target_deg=s["target_deg"],
                             duration=s["duration"], dt=s["dt"], Z=s["Z"], eps=s["eps"],
                             starts_deg=tuple(s["starts_deg"]), **babbling)
    with tempfile.TemporaryDirectory(prefix="mfal-sensors-") as tmp:
        write_simulated_recordings(tmp, seed, exp, sensor=_sensor(json.loads(s["sensor"])))
        demos = load_recordings(tmp, kind="demonstration")
        babbling = load_recordings(tmp, kind="babbling")
    return demos, babbling


def _key(s: dict) -> tuple:
    keys = ("true_weights", "target_deg", "duration", "dt", "Z", "eps", "starts_deg")
    key = tuple((k, tuple(s[k]) if isinstance(s[k], list) else s[k]) for k in keys)
    return key + (("babbling", tuple(sorted(s["babbling"].items()))),
                  ("sensor", json.dumps(s.get("sensor", {}), sort_keys=True)))


SENSOR_FIELDS = ("mixing", "gains", "offsets", "noise_std")


def _sensor(fields: dict) -> SensorModel:
    """The SensorModel with ``fields`` replacing its defaults (lists as tuples)."""
    def tup(v):
        return tuple(tup(x) for x in v) if isinstance(v, (list, tuple)) else v
    return SensorModel(**{k: tup(v) for k, v in fields.items()})


@functools.lru_cache(maxsize=2)
def _validated_subsample(seed: int, settings_json: str) -> Subsample:
    """The trial's cross-validated subsample, chosen once with all channels.

    Every combination then learns from the same transitions: validated per
    combination, one that retries would learn from other data than one that does
    not, and the comparison of Table II would mix data draws with channel sets.
    """
    s = json.loads(settings_json)
    demo_recs, babbling_recs = _recordings(seed, _key(s))
    demos = demonstrations_from_recordings(demo_recs, CHANNELS, s["dt"], s["duration"],
                                           np.deg2rad(s["target_deg"]))
    data = transitions_from_recordings(babbling_recs, CHANNELS, s["dt"])
    return validated_subsample(demos, data, s, np.random.default_rng([seed, 1]))


def _pipeline(settings: dict) -> dict:
    """The settings of studies.learn's pipeline (the study's others describe the simulation),
    with the greedy step over every recorded candidate unless the study says otherwise
    (``mfal learn`` holds it near the data by default)."""
    pipeline = {k: v for k, v in settings.items() if k in LEARN_SETTINGS}
    pipeline["model_free"] = {"support_radius": None, **settings["model_free"]}
    return pipeline


def _method(channels: tuple):
    def method(settings: dict, rng: np.random.Generator) -> dict:
        seed = int(rng.integers(2**31))
        demo_recs, babbling_recs = _recordings(seed, _key(settings))
        sub = _validated_subsample(seed, json.dumps(settings, sort_keys=True))
        pipeline = _pipeline(settings)
        learnt = learn_from_recordings(demo_recs, babbling_recs, channels, pipeline, rng,
                                       subsample=sub, true_weights=settings["true_weights"])
        metrics, curves = mwal_record(learnt.mwal, settings["true_weights"])
        transfer, plans = maccepa_transfer(pipeline, learnt.weights,
                                           settings["starts_deg"], settings["true_weights"])
        metrics.update(cv_retries=sub.retries, cv_accepted=float(sub.accepted),
                       cv_td_error=sub.score, td_error=learnt.td_error, **transfer)
        return {"metrics": metrics, "curves": {**curves, "plans": {"maccepa": plans}}}
    method.__doc__ = f"Model-free MWAL from recordings with EMG channels {'+'.join(channels)}."
    return method


def table_two_deviations(methods: dict) -> dict | None:
    """Each channel set's deviation from all three channels: ``max |mean w - mean w_all|``.

    Table II's pattern: every pair within 0.05, the single channels that see one muscle
    (``u1``, ``u2``) at least twice as far as the worst pair, the mixed ``u3`` close.
    ``None`` unless all seven sets are in ``methods``.
    """
    if not set(COMBINATIONS) <= set(methods):
        return None
    mean = {m: np.asarray(methods[m]["weights"]["mean"], dtype=float) for m in COMBINATIONS}
    return {m: float(np.max(np.abs(w - mean["u1+u2+u3"]))) for m, w in mean.items()}


def table_two_standard_errors(methods: dict) -> dict | None:
    """Standard error of each deviation of :func:`table_two_deviations`, paired by trial.

    Every channel set learns from the same recordings in a trial, so the differences
    ``w_set - w_all`` are taken per trial; the error is that of their mean, ``std / sqrt(n)``
    (``ddof=1``), of the signed difference in the weight at which the deviation peaks
    (not of the ``max |.|``, which sits above 0 even when the sets agree).  ``values`` are
    paired by position, trial ``i`` of every set being the same recordings; an unfinished
    trial is ``None`` and leaves the pair out, so the error may rest on fewer trials than
    the deviation's means.  ``None`` unless all seven sets are in ``methods`` with
    per-trial ``values`` of one length; NaN with fewer than two trials that both sets
    finished.
    """
    if not set(COMBINATIONS) <= set(methods) or any(
            "values" not in methods[m]["weights"] for m in COMBINATIONS):
        return None
    if len({len(methods[m]["weights"]["values"]) for m in COMBINATIONS}) != 1:
        return None  # not one trial per position: pairing would mix recordings

    def per_trial(m):
        return np.array([np.full(3, np.nan) if w is None else w
                         for w in methods[m]["weights"]["values"]], dtype=float)
    ref = per_trial("u1+u2+u3")
    errors = {}
    for m in COMBINATIONS:
        d = per_trial(m) - ref
        d = d[np.all(np.isfinite(d), axis=1)]
        if len(d) < 2:
            errors[m] = float("nan")
            continue
        peak = int(np.argmax(np.abs(d.mean(axis=0))))
        errors[m] = float(d[:, peak].std(ddof=1) / np.sqrt(len(d)))
    return errors


def table(summary: dict) -> str:
    """Table II layout: learnt weights per channel combination, ours beside the paper's."""
    methods = summary["methods"]
    basis = summary.get("settings", {}).get("model_free", {}).get("basis", "laplacian")
    lines = [f"# Sensor-placement study (Table II), {trials_text(summary['trials'])}, "
             f"seed {summary['seed']}, true weights {summary['true_weights']}", "",
             "Mean ± s.d. over trials (no ± with one trial). The learner's value basis is "
             + ("the paper's graph Laplacian." if basis == "laplacian" else
                f"the study's `{basis}` (a state grid times (1, u, u u^T) of the whitened "
                f"channels, greedy over recorded actions), not the paper's graph Laplacian."),
             "",
             "| EMG signals | w1 | w2 | w3 | paper (w1, w2, w3) | runs on the simplex's edge | "
             "runs at the iteration cap | CV retries (3 channels) | MACCEPA hit error [deg] | "
             "MACCEPA impact velocity [rad/s] | MACCEPA effort |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in COMBINATIONS:
        if name not in methods:
            continue
        e = methods[name]
        n = sum(v is not None for v in e["weights"].get("values", [None, None]))
        # one trial has no spread: "± 0.00" beside the paper's s.d. would read as agreement
        w = [f"{m:.2f} ± {s:.2f}" if n != 1 else f"{m:.2f}"
             for m, s in zip(e["weights"]["mean"], e["weights"]["std"])]
        lines.append(f"| ({name.replace('+', ', ')}) | " + " | ".join(w) +
                     f" | {PAPER[name]} | {edge_runs(e)} | {capped_runs(e)} | "
                     f"{e['cv_retries']['mean']:.1f} | "
                     f"{e['hit_error_maccepa']['mean']:.2f} | "
                     f"{e['impact_velocity_maccepa']['mean']:.2f} | "
                     f"{e['effort_maccepa']['mean']:.3f} |")
    dev = table_two_deviations(methods)
    if dev is not None:
        se = table_two_standard_errors(methods) or {}

        def cell(m):
            return f"{dev[m]:.3f}" + (f" ± {se[m]:.3f}" if np.isfinite(se.get(m, np.nan))
                                      else "")
        pairs = ", ".join(f"({m.replace('+', ', ')}) {cell(m)}"
                          for m in ("u1+u2", "u1+u3", "u2+u3"))
        singles = ", ".join(f"{m} {cell(m)}" for m in ("u1", "u2", "u3"))
        lines += ["", f"Deviation from all three channels, max |mean w - mean w_(u1, u2, u3)| "
                      f"(Table II: pairs <= 0.05, u1 and u2 at least 2x the worst pair, u3 "
                      f"close): pairs {pairs}; single channels {singles}. A run stopped at "
                      f"the iteration cap counts with its last iterate (the column above "
                      f"counts them): its weights may still be circling."]
        if any(np.isfinite(v) for v in se.values()):  # one trial has no standard error
            lines += ["", "± : standard error of the deviation over the trials (paired by "
                          "trial: every set learns from the same recordings)."]
    return "\n".join(lines) + "\n"


def method_name(name: str) -> str:
    """The study's name of a channel set given in any order, with spaces: "u2 + u1" is
    "u1+u2"; any other name unchanged (the runner then calls it unknown)."""
    channels = [c.strip() for c in name.split("+")]
    if set(channels) <= set(CHANNELS):
        twice = sorted({c for c in channels if channels.count(c) > 1})
        if twice:
            raise ValueError(f"methods: {name!r} names {', '.join(twice)} more than once")
        return "+".join(c for c in CHANNELS if c in channels)
    return name


def check_settings(settings: dict) -> None:
    """Refuse babbling options ``ExperimentSettings`` lacks, sensor fields ``SensorModel``
    lacks, and pipeline settings :func:`studies.learn.check_settings` refuses."""
    babbling = settings.get("babbling")
    if not isinstance(babbling, dict):
        raise ValueError(f"babbling: expected a dict of ExperimentSettings.babbling_* "
                         f"options, got {babbling!r}")
    known = {f.removeprefix("babbling_") for f in ExperimentSettings.__dataclass_fields__
             if f.startswith("babbling_")}
    unknown = sorted(set(babbling) - known)
    if unknown:
        raise ValueError(f"babbling: unknown option(s) {unknown}; known: {sorted(known)}")
    ExperimentSettings(**{f"babbling_{k}": v for k, v in babbling.items()}).check_babbling()
    sensor = settings.get("sensor", {})
    if not isinstance(sensor, dict):
        raise ValueError(f"sensor: expected a dict of SensorModel fields, got {sensor!r}")
    unknown = sorted(set(sensor) - set(SENSOR_FIELDS))
    if unknown:
        raise ValueError(f"sensor: unknown field(s) {unknown}; known: {list(SENSOR_FIELDS)}")
    try:
        _sensor(sensor)
    except (ValueError, TypeError) as error:
        raise ValueError(f"sensor.{error}") from None
    check_pipeline(_pipeline(settings))


STUDY = Study(
    name="sensors",
    settings=SETTINGS,
    methods={name: _method(ch) for name, ch in COMBINATIONS.items()},
    default_methods=tuple(COMBINATIONS),
    table=table,
    figures=sensor_figures,
    extra={"trials": 10},
    check=check_settings,
    method_name=method_name,
)
