"""One MWAL run on the wrist: model-free against model-based, side by side (issue 6).

Measures the wall time of complete MWAL runs (learning only, no transfer plans)
for the model-based oracle (ILQG + rollouts on the wrist, cold- or warm-started as the
study's ``mb_warm_start`` says) and the model-free oracle (LSPIf/LSTDf on M auxiliary
transitions from the study's design, with the study's basis
quadratic in u over a state grid, and with the paper's graph Laplacian),
interleaved in one process, and how the model-free cost grows with M and with
the horizon N at a fixed dt * N = 0.5 s (so dt changes with N; the expert, its
demonstrations and the MWAL iterations change with it).  Medians over repeats, each
table interleaved; writes benchmarks/results/mwal.md.

    python benchmarks/bench_mwal.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import models
from mfal.model_based import ModelBasedOracle
from mfal.mwal import mwal
from studies import wrist
from studies.auxiliary import auxiliary_transitions
from studies.mf_setup import model_free_oracle

OUT = Path(__file__).parent / "results" / "mwal.md"


def _mb_run(settings):
    demos, ve = wrist.demonstrations(json.dumps(settings, sort_keys=True))
    basis = wrist.basis_from(settings)
    t0 = time.perf_counter()
    oracle = ModelBasedOracle(models.wrist(), basis, demos.start_states, settings["dt"],
                              settings["horizon"], solver=settings["solver"],
                              warm_start=settings.get("mb_warm_start", False))
    res = mwal(oracle, ve, ranges=basis.scales, true_weights=settings["true_weights"],
               **settings["mwal"])
    return time.perf_counter() - t0, res


def _mf_run(settings, samples, seed, key="model_free"):
    demos, ve = wrist.demonstrations(json.dumps(settings, sort_keys=True))
    basis = wrist.basis_from(settings)
    rng = np.random.default_rng(seed)
    plant = models.wrist()
    aux = settings["auxiliary"]
    data = auxiliary_transitions(plant, settings["dt"], samples, rng, state_box=aux["state_box"],
                                 design=wrist.design(settings))
    t0 = time.perf_counter()
    oracle = model_free_oracle(data, basis, demos.start_states, settings["horizon"],
                               settings[key], rng, control_box=plant.control_bounds)
    res = mwal(oracle, ve, ranges=basis.scales, true_weights=settings["true_weights"],
               **settings["mwal"])
    return time.perf_counter() - t0, res


def main(repeats: int = 5) -> str:
    s = dict(wrist.SETTINGS)
    rows, mb_t, mf_t, lap_t = [], [], [], []
    its = {"mb": [], "mf": [], "lap": []}
    wrist.demonstrations(json.dumps(s, sort_keys=True))      # build and warm up once
    _mb_run(s)
    for r in range(repeats):                                  # interleaved peers
        t, res_mb = _mb_run(s)
        mb_t.append(t)
        its["mb"].append(res_mb.iterations)
        t, res_mf = _mf_run(s, s["auxiliary"]["samples"], r)
        mf_t.append(t)
        its["mf"].append(res_mf.iterations)
        t, res_lap = _mf_run(s, s["auxiliary"]["samples"], r, "model_free_laplacian")
        lap_t.append(t)
        its["lap"].append(res_lap.iterations)

    def medians(ts, it):  # over the repeats (data draws differ per repeat)
        return np.median(ts), np.median(it), np.median(np.array(ts) / np.array(it)) * 1e3

    def row(label, ts, it):
        run, n, per = medians(ts, it)
        return f"| {label} | {run:.2f} | {n:.0f} | {per:.1f} | {run / np.median(mb_t):.2f} |"

    M0 = s["auxiliary"]["samples"]
    rows.append(row("model-based (ILQG + rollouts)", mb_t, its["mb"]))
    rows.append(row(f"model-free, grid (x) quadratic in u (study default), M = {M0}",
                    mf_t, its["mf"]))
    rows.append(row(f"model-free, graph Laplacian (paper), M = {M0}", lap_t, its["lap"]))
    cases = [(M, s["dt"], s["horizon"]) for M in sorted({300, 600, 1200, 2400, M0})]
    cases += [(M0, dt, N) for dt, N in ((0.05, 10), (0.025, 20), (0.0125, 40))]
    runs = {c: ([], []) for c in cases}
    for M, dt, N in cases:                                    # expert per dt, untimed
        wrist.demonstrations(json.dumps({**s, "dt": dt, "horizon": N}, sort_keys=True))
    for r in range(repeats):                                  # interleaved, as above
        for M, dt, N in cases:
            t, res = _mf_run({**s, "dt": dt, "horizon": N}, M, r)
            runs[(M, dt, N)][0].append(t)
            runs[(M, dt, N)][1].append(res.iterations)
    ref = medians(*runs[(M0, s["dt"], s["horizon"])])
    growth = []
    for (M, dt, N), (ts, it) in runs.items():
        run, n, per = medians(ts, it)
        growth.append(f"| {M} | {dt:g} | {N} | {run:.2f} | {n:.0f} | {per:.1f} | "
                      f"{run / ref[0]:.2f} | {per / ref[2]:.2f} |")
    text = "\n".join([
        "# One MWAL run on the wrist: model-free vs model-based", "",
        f"Machine: 2 cores, shared and noisy. Medians of {repeats} interleaved runs. "
        "Learning only (oracle construction + MWAL), demonstrations prepared once.", "",
        "| method | run [s] | MWAL iterations (median) | per iteration [ms] | time ratio to MB |",
        "|---|---|---|---|---|", *rows, "",
        "## Model-free cost (study default basis) against M and the horizon N", "",
        f"Medians of {repeats} runs (seeds as above), all rows interleaved. The N rows keep "
        "dt * N = 0.5 s, so dt changes with N, and with it the expert and the number of MWAL "
        "iterations; compare per iteration. Ratios to the M = "
        f"{M0}, N = {s['horizon']} row.", "",
        "| samples M | dt [s] | horizon N | run [s] | MWAL iterations (median) | "
        "per iteration [ms] | run ratio | per-iteration ratio |",
        "|---|---|---|---|---|---|---|---|", *growth, ""])
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(text)
    return text


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--repeats", type=int, default=5)
    print(main(p.parse_args().repeats))
