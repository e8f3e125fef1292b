"""Recording pipeline speed and accuracy on the simulated experiment; medians of repeats.

Target (issue 8): preprocessing 15 demonstration trials plus 15,000 babbling samples
"in a few seconds".  Peers in the same run: bare ``scipy.signal.sosfiltfilt`` over the
same arrays (the least any Butterworth pipeline must spend) and ``rng.choice`` for the
subsampler.  Accuracy: preprocessed trials against the plans the simulator executed
(re-solved from each file's recorded start angle), impact times against the truth, and
grid-cell coverage of the 900 + 200 subsample against random choice.

Run from the repository root: ``python benchmarks/bench_recordings.py``.
Writes ``benchmarks/results/recordings.md``.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.signal import butter, sosfiltfilt
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parent
sys.path[:0] = [str(ROOT.parent)]

from mfal.babbling import (
    scaled_points,
    split_train_test,
    subsample_uniform,
    transitions_from_recordings,
)
from mfal.preprocessing import Smoothing, demonstrations_from_recordings, preprocess_trial
from mfal.recordings import load_recordings
from models import wrist
from ocp import solve_dms
from studies.recordings_sim import (
    ExperimentSettings,
    SensorModel,
    hitting_problem,
    write_simulated_recordings,
)
from timing import timed  # noqa: E402  (benchmarks/timing.py)

REPEATS = 7
CHANNELS = ["u1", "u2", "u3"]


def bare_filtering(recs, smoothing: Smoothing):
    sos = butter(smoothing.order, smoothing.angle_cutoff, fs=500.0, output="sos")
    for r in recs:
        sosfiltfilt(sos, r.angle)
        sosfiltfilt(sos, r.emg, axis=0)


def coverage(tr, idx, bins=4):
    z = scaled_points(tr)[idx]
    cells = np.minimum((z * bins).astype(int), bins - 1)
    _, counts = np.unique(cells, axis=0, return_counts=True)
    return counts.size, counts.max(), counts.std() / counts.mean()


def accuracy(demos, s: ExperimentSettings, sensor: SensorModel):
    plant = wrist()
    gain = np.asarray(sensor.mixing) * np.asarray(sensor.gains)[:, None]
    rows, by_label = [], {}
    for rec in demos:
        x, u, t_imp = preprocess_trial(rec, CHANNELS, s.dt, s.duration)
        plan = solve_dms(hitting_problem(s, plant, np.deg2rad(float(rec.metadata["start_deg"]))))
        clean = plan.u @ gain.T + np.asarray(sensor.offsets)
        rows.append([abs(t_imp - float(rec.metadata["true_impact_time"])) * 1e3,
                     np.rad2deg(np.abs(x[:, 0] - plan.x[:, 0])).max(),
                     abs(x[-1, 1] - plan.x[-1, 1]),
                     np.sqrt(np.mean((x[:, 1] - plan.x[:, 1]) ** 2)),
                     np.sqrt(np.mean((u - clean) ** 2))])
        by_label.setdefault(rec.start_label, []).append((x, plan.x))
    mean_errors = []
    for pairs in by_label.values():
        x = np.mean([p[0] for p in pairs], axis=0)
        truth = np.mean([p[1] for p in pairs], axis=0)
        mean_errors.append([np.rad2deg(np.abs(x[:, 0] - truth[:, 0])).max(),
                            abs(x[-1, 1] - truth[-1, 1])])
    return np.asarray(rows), np.asarray(mean_errors)


def main() -> None:
    s, sensor, smoothing = ExperimentSettings(), SensorModel(), Smoothing()
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        write_simulated_recordings(tmp, seed=0, settings=s, sensor=sensor)
        t_write = time.perf_counter() - t0
        t_load = timed(lambda: load_recordings(tmp, expected_rate=s.sample_rate))
        recs = load_recordings(tmp, expected_rate=s.sample_rate)
    demos = [r for r in recs if r.kind == "demonstration"]
    babbling = [r for r in recs if r.kind == "babbling"]

    def pipeline():
        demonstrations_from_recordings(demos, CHANNELS, s.dt, s.duration, smoothing=smoothing)
        tr = transitions_from_recordings(babbling, CHANNELS, s.dt, smoothing=smoothing)
        split_train_test(tr, 900, 200, np.random.default_rng(0))

    t_demo = timed(lambda: demonstrations_from_recordings(demos, CHANNELS, s.dt, s.duration,
                                                          smoothing=smoothing))
    t_trans = timed(lambda: transitions_from_recordings(babbling, CHANNELS, s.dt,
                                                        smoothing=smoothing))
    tr = transitions_from_recordings(babbling, CHANNELS, s.dt, smoothing=smoothing)
    t_grid = timed(lambda: subsample_uniform(tr, 1100, np.random.default_rng(0)))
    t_kd = timed(lambda: subsample_uniform(tr, 1100, np.random.default_rng(0), method="kdtree"),
                 repeats=3)
    t_rand = timed(lambda: np.random.default_rng(0).choice(tr.M, 1100, replace=False))
    t_total = timed(pipeline)
    t_bare = timed(lambda: bare_filtering(recs, smoothing))

    acc, mean_acc = accuracy(demos, s, sensor)
    rng = np.random.default_rng(1)
    cov = {"grid": coverage(tr, subsample_uniform(tr, 1100, rng)),
           "kdtree": coverage(tr, subsample_uniform(tr, 1100, rng, method="kdtree")),
           "random": coverage(tr, rng.choice(tr.M, 1100, replace=False))}

    out += ["# Recording pipeline (issue 8)", "",
            f"Simulated experiment ({len(demos)} demonstration trials, "
            f"{sum(r.n_samples for r in babbling)} babbling samples in {len(babbling)} bursts, "
            f"{s.sample_rate:g} Hz, channels {', '.join(sensor.names)}); "
            f"`python benchmarks/bench_recordings.py`, medians of "
            f"{REPEATS} runs on a shared 2-core machine.", "",
            f"## Speed (target: a few seconds for {len(demos)} trials + "
            f"{s.babbling_samples:,} babbling samples)", "",
            "| step | median [ms] |", "|---|---|",
            f"| load {len(recs)} CSV files (validated) | {t_load * 1e3:.1f} |",
            f"| {len(demos)} trials -> {len(s.starts_deg)} mean demonstrations | "
            f"{t_demo * 1e3:.1f} |",
            f"| {s.babbling_samples:,} samples -> {tr.M} transitions | {t_trans * 1e3:.1f} |",
            f"| grid subsample 900 + 200 | {t_grid * 1e3:.1f} |",
            f"| kd-tree thinning 900 + 200 (median of 3) | {t_kd * 1e3:.1f} |",
            f"| peer: `rng.choice` 1100 | {t_rand * 1e3:.2f} |",
            f"| **whole pipeline** (demos + transitions + grid split) | **{t_total * 1e3:.1f}** |",
            f"| peer: bare `sosfiltfilt` over the same arrays | {t_bare * 1e3:.1f} |", "",
            f"Pipeline / bare filtering: {t_total / t_bare:.1f}x.  Writing the simulated "
            f"files ({len(demos)} DMS solves, simulation, CSV) took {t_write:.1f} s once.", "",
            f"## Accuracy against the executed plans ({len(demos)} trials)", "",
            "Each trial is compared with the DMS plan re-solved from its recorded start angle "
            f"(defaults: `Smoothing()` = {smoothing.angle_cutoff:g} Hz, order {smoothing.order}, "
            f"{smoothing.edge} edges; impact by deceleration; angle noise "
            f"{s.angle_noise_deg:g} deg; EMG noise {', '.join(f'{v:g}' for v in sensor.noise_std)}"
            ").", "",
            "| quantity | median | max |", "|---|---|---|"]
    names = ["impact time error [ms]", "max angle error [deg]", "impact velocity error [rad/s]",
             "velocity RMS error [rad/s]", "EMG (u1..u3) RMS error vs clean sensor"]
    for name, col in zip(names, acc.T):
        out.append(f"| {name} | {np.median(col):.3f} | {col.max():.3f} |")
    out += ["", f"Mean demonstrations ({s.trials_per_start} trials averaged) against the mean "
            f"of their plans, worst of the {len(s.starts_deg)} starts: angle "
            f"{mean_acc[:, 0].max():.3f} deg, impact velocity {mean_acc[:, 1].max():.3f} rad/s."]
    out += ["", "## Coverage of the 900 + 200 subsample (5-D scaled (q, qdot, u1, u2, u3), "
            "4 bins per dimension)", "",
            "| method | occupied cells | most points in one cell | cell-count CV |",
            "|---|---|---|---|"]
    for name, (cells, most, cv) in cov.items():
        out.append(f"| {name} | {cells} | {most} | {cv:.2f} |")
    eD = demonstrations_from_recordings(demos, CHANNELS, s.dt, s.duration, smoothing=smoothing)
    z = np.hstack([tr.x, tr.u])
    lo, span = z.min(axis=0), np.ptp(z, axis=0)
    zd = np.hstack([eD.x[:, :-1].reshape(-1, 2), eD.u.reshape(-1, len(CHANNELS))])
    tree = cKDTree((z - lo) / span)
    to_demo, _ = tree.query((zd - lo) / span)
    among, _ = tree.query((z - lo) / span, k=2)
    inside = np.mean(np.all((zd >= lo) & (zd <= lo + span), axis=1))
    out += ["", "## Do the babbling data cover the demonstrations?", "",
            f"{inside:.0%} of the {len(zd)} demonstration state-actions lie inside the babbling "
            f"data's box; nearest-neighbour distance (scaled space) from a demonstration point "
            f"to the babbling data: median {np.median(to_demo):.3f}, max {to_demo.max():.3f}, "
            f"against {np.median(among[:, 1]):.3f} between babbling points.  Demonstrations reach "
            f"{zd[:, 1].max():.1f} rad/s (babbling: {z[:, 1].max():.1f}) and wind up to "
            f"{np.rad2deg(zd[:, 0].min()):.0f} deg first (babbling: "
            f"{np.rad2deg(z[:, 0].min()):.0f} deg).  Tune `ExperimentSettings.babbling_*` if "
            f"the learner needs more support there."]
    text = "\n".join(out) + "\n"
    results = ROOT / "results"
    results.mkdir(exist_ok=True)
    (results / "recordings.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
