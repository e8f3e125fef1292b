"""One MWAL run on the wrist: model-free against model-based, side by side (issue 6).

Measures the wall time of complete MWAL runs (learning only, no transfer plans)
for the model-based oracle (ILQG + rollouts on the wrist, cold- or warm-started as the
study's ``mb_warm_start`` says) and the model-free oracle (LSPIf/LSTDf on M auxiliary
transitions from the study's design, with the study's basis
quadratic in u over a state grid, and with the paper's graph Laplacian),
interleaved in one process, and how the model-free cost grows with M and with
the horizon.  Medians over repeats; writes benchmarks/results/mwal.md.

    python benchmarks/bench_mwal.py [--repeats 3]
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


def main(repeats: int = 3) -> str:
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

    def row(label, ts, it):  # medians over the repeats (data draws differ per repeat)
        per = np.median(np.array(ts) / np.array(it)) * 1e3
        return (f"| {label} | {np.median(ts):.2f} | {np.median(it):.0f} | {per:.1f} | "
                f"{np.median(ts) / np.median(mb_t):.2f} |")

    rows.append(row("model-based (ILQG + rollouts)", mb_t, its["mb"]))
    rows.append(row(f"model-free, grid (x) quadratic in u (study default), M = "
                    f"{s['auxiliary']['samples']}", mf_t, its["mf"]))
    rows.append(row(f"model-free, graph Laplacian (paper), M = {s['auxiliary']['samples']}",
                    lap_t, its["lap"]))
    growth = []
    for M in (300, 600, 1200, 2400):
        t, res = _mf_run(s, M, 0)
        growth.append(f"| M = {M} | N = {s['horizon']} | {t:.2f} | "
                      f"{t / res.iterations * 1e3:.1f} |")
    for dt, N in ((0.05, 10), (0.025, 20), (0.02, 25), (0.0125, 40)):
        sN = {**s, "dt": dt, "horizon": N}
        t, res = _mf_run(sN, s["auxiliary"]["samples"], 0)
        growth.append(f"| M = {s['auxiliary']['samples']} | N = {N} | {t:.2f} | "
                      f"{t / res.iterations * 1e3:.1f} |")
    text = "\n".join([
        "# One MWAL run on the wrist: model-free vs model-based", "",
        f"Machine: 2 cores, shared and noisy. Medians of {repeats} interleaved runs. "
        "Learning only (oracle construction + MWAL), demonstrations prepared once.", "",
        "| method | run [s] | MWAL iterations (median) | per iteration [ms] | time ratio to MB |",
        "|---|---|---|---|---|", *rows, "",
        "## Model-free cost (study default basis) against M and the horizon (one run each)", "",
        "| samples | horizon | run [s] | per iteration [ms] |", "|---|---|---|---|", *growth, ""])
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(text)
    return text


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--repeats", type=int, default=3)
    print(main(p.parse_args().repeats))
