"""Issue 6: MF-MWAL's weight error on the wrist against the number of auxiliary samples M.

The wrist study's MF method (6 x 6 state grid x (1, u, u u^T), the study's box and
MWAL settings, trial seeds of ``mfal study wrist --seed 0``) with M uniform
transitions, for two ridge rules:

- ``fixed``: the study's relative ridge 2e-2 (of ``trace(A) / size``, so its weight
  against the data stays the same at every M);
- ``1/M``: 2e-2 x 600 / M, so that the ridge's pull fades as data are added.

Run from the repository root: ``python benchmarks/wrist_mf_samples.py [trials] [M,...]``.
Writes ``benchmarks/results/wrist_mf_samples.md``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path[:0] = [str(ROOT.parent), str(ROOT)]

from mfal.mwal import mwal  # noqa: E402
from models import wrist  # noqa: E402
from studies import wrist as study  # noqa: E402
from studies.auxiliary import auxiliary_transitions  # noqa: E402
from studies.mf_setup import model_free_oracle  # noqa: E402
from studies.runner import trial_seed  # noqa: E402

TRIALS = int(sys.argv[1]) if len(sys.argv) > 1 else 20
SAMPLES = tuple(int(m) for m in sys.argv[2].split(",")) if len(sys.argv) > 2 \
    else (600, 1200, 2400, 4800)
RIDGE = 2e-2


def run(M: int, ridge: float) -> tuple[list, list, list]:
    S = study.SETTINGS
    demos, ve = study.demonstrations(json.dumps(S, sort_keys=True))
    basis = study.basis_from(S)
    wt = np.array(S["true_weights"])
    errors, weights, times = [], [], []
    for trial in range(TRIALS):
        rng = np.random.default_rng(trial_seed(0, trial))
        plant, aux = wrist(), S["auxiliary"]
        data = auxiliary_transitions(plant, S["dt"], M, rng, state_box=aux["state_box"])
        t0 = time.perf_counter()
        oracle = model_free_oracle(data, basis, demos.start_states, S["horizon"],
                                   {**S["model_free"], "ridge": ridge}, rng,
                                   control_box=plant.control_bounds)
        r = mwal(oracle, ve, ranges=basis.scales, true_weights=wt, **S["mwal"])
        times.append(time.perf_counter() - t0)
        errors.append(float(np.linalg.norm(r.weights - wt)))
        weights.append(r.weights)
    return errors, weights, times


def main() -> None:
    lines: list[str] = []

    def out(s: str = "") -> None:
        print(s, flush=True)
        lines.append(s)

    out("# Wrist: MF-MWAL weight error against the number of auxiliary samples (issue 6)\n")
    out(f"{TRIALS} trials per row (seeds of `mfal study wrist --seed 0`), the study's MF "
        "settings except M and the ridge. Target <= 0.05 at M = 600 (paper 0.033 +- 0.021).\n")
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
    (ROOT / "results" / "wrist_mf_samples.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
