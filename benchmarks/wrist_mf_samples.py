"""Issue 6: MF-MWAL's weight error on the wrist against the number of auxiliary samples M.

The wrist study's MF method before 2026-12-14 (6 x 6 state grid x (1, u, u u^T), its box and
MWAL settings then, trial seeds of ``mfal study wrist --seed 0``) with M uniform
transitions, for two ridge rules:

- ``fixed``: the study's relative ridge 2e-2 (of ``trace(A) / size``, so its weight
  against the data stays the same at every M);
- ``1/M``: 2e-2 x 600 / M, so that the ridge's pull fades as data are added.

Run from the repository root: ``python benchmarks/wrist_mf_samples.py [trials] [M,...]``.
Writes ``benchmarks/results/wrist_mf_samples.md``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path[:0] = [str(ROOT.parent), str(ROOT)]

import wrist_case as wc  # noqa: E402
from timing import Report  # noqa: E402

TRIALS = int(sys.argv[1]) if len(sys.argv) > 1 else 20
SAMPLES = tuple(int(m) for m in sys.argv[2].split(",")) if len(sys.argv) > 2 \
    else (600, 1200, 2400, 4800)
RIDGE = 2e-2


def run(M: int, ridge: float) -> tuple[list, list, list]:
    S, _, _, _ = wc.study_case()
    wt = np.array(S["true_weights"])
    errors, weights, times = [], [], []
    for trial in range(TRIALS):
        t0 = time.perf_counter()
        _, _, oracle = wc.study_trial(trial, M, {**wc.STUDY_MF_BEFORE, "ridge": ridge})
        r = wc.study_mwal(oracle)
        times.append(time.perf_counter() - t0)
        errors.append(float(np.linalg.norm(r.weights - wt)))
        weights.append(r.weights)
    return errors, weights, times


def main() -> None:
    out = Report(ROOT / "results" / "wrist_mf_samples.md")
    out("# Wrist: MF-MWAL weight error against the number of auxiliary samples (issue 6)\n")
    out(f"{TRIALS} trials per row (seeds of `mfal study wrist --seed 0`), the study's MF "
        "settings before 2026-12-14 (6 x 6 grid for both parts, uniform draws, MWAL "
        "without `cycle_tol`) "
        "except M and the ridge. Target <= 0.05 at M = 600 (paper 0.033 +- 0.021).\n")
    out("| M | ridge rule | ridge | weight error: mean +- sd | median | mean weights | "
        "run [s], median |")
    out("|---|---|---|---|---|---|---|")
    for M in SAMPLES:
        rules = [("fixed", RIDGE)] + ([("1/M", RIDGE * 600 / M)] if M != 600 else [])
        for rule, ridge in rules:
            e, w, t = run(M, ridge)
            out(f"| {M} | {rule} | {ridge:.3g} | {np.mean(e):.3f} +- {np.std(e):.3f} | "
                f"{np.median(e):.3f} | {np.round(np.mean(w, axis=0), 3).tolist()} | "
                f"{np.median(t):.1f} |")
    out("\nRun times are each row's median under the load of its own moment (on the shared "
        "2-core machine): they are not comparable between rows (see `bench_model_free.py` "
        "for the cost against M).")
    out.save()


if __name__ == "__main__":
    main()
