"""Step 6 by the predicted path (``evaluation="path"``) against LSTDf, measured.

Peers in the same run, on the same draws of the auxiliary data:

- **A. The oracle at ``w*``** (issue 6's value error), ``--draws`` draws of the wrist
  study's 600 Halton transitions (seeds 0..draws-1): LSTDf (the default) and the predicted
  path with LSTD's ridge at 1e-2 (the policy's), 1e-3 and 1e-4.  Per row: the value error
  (``mean |v(w*) - expert| / range``), its split into the evaluation's error against a
  rollout of the same greedy policy on the true wrist and that policy's gap to the expert
  (signed means, accuracy / velocity / effort), and the median time of one oracle call
  (3 per draw) with its ratio to LSTDf's;
- **B. The wrist study's ``mf``** (``run_study``, ``--trials`` trials, seed 0, each of the
  study's three true weights) with LSTDf and with the path at ridge 1e-4: MWAL's weight
  error, mean weights and the study's own value check;
- **C. The README's pendulum** (``benchmarks/new_plant_mf.py``'s task, 6 draws): the
  same two evaluations, the policy's ridge 1e-2 and 1e-3.

    python benchmarks/wrist_path_values.py [--draws 20] [--trials 20] [--out FILE.md]
"""

from __future__ import annotations

import json
import time

import numpy as np

from mfal import ModelFreeOracle, feature_expectations, mwal
from mfal.model_based import expert_demonstrations
from mfal.model_based_check import greedy_policy_check
from mfal.product_basis import GaussianGrid, QuadraticInControls
from models import wrist
from new_plant_mf import BASIS, DT, N, STARTS, W_TRUE, pendulum
from studies import wrist as wrist_study
from studies.auxiliary import auxiliary_transitions
from timing import arguments, timed_study, write_results

EVALUATIONS = (("LSTDf (default)", {}),
               ("path, ridge 1e-2", {"evaluation": "path"}),
               ("path, ridge 1e-3", {"evaluation": "path", "evaluation_ridge": 1e-3}),
               ("path, ridge 1e-4", {"evaluation": "path", "evaluation_ridge": 1e-4}))
WEIGHTS = ([0.5, 0.03, 0.47], [0.45, 0.03, 0.52], [0.6, 0.03, 0.37])
INTRO = ("Errors are range-normalised, signed means (accuracy, velocity, effort); the value "
         "error is the mean over features of their absolute sum (issue 6's measure). Times: "
         "medians, this run")


def signed(rows) -> str:
    return "(" + ", ".join(f"{v:+.3f}" for v in np.mean(rows, axis=0)) + ")"


def oracle_rows(draws: int) -> list[str]:
    s = wrist_study.SETTINGS
    _, ve = wrist_study.demonstrations(json.dumps(s, sort_keys=True))
    plant = wrist()
    lines = [f"## A. The oracle at w* = {tuple(s['true_weights'])}, {draws} draws", "",
             "| step 6 | value error (mean ± s.d.) | evaluation error | policy gap | "
             "call [ms] | call / LSTDf's |", "|---|---|---|---|---|---|"]
    base = None
    for label, extra in EVALUATIONS:
        errs, evals, gaps, times = [], [], [], []
        for seed in range(draws):
            oracle, _ = wrist_study.model_free_setup(s, np.random.default_rng(seed),
                                                     {**s["model_free"], **extra})
            for _ in range(3):  # the median of repeated calls: the machine is shared
                t = time.perf_counter()
                oracle(s["true_weights"])
                times.append(time.perf_counter() - t)
            check = greedy_policy_check(oracle, plant, s["true_weights"], expert_values=ve)
            evals.append(check.evaluation_error)
            gaps.append(check.policy_gap)
            errs.append(np.mean(np.abs(check.evaluation_error + check.policy_gap)))
        call = float(np.median(times))
        base = base or call
        lines.append(f"| {label} | {np.mean(errs):.3f} ± {np.std(errs):.3f} | {signed(evals)} "
                     f"| {signed(gaps)} | {1e3 * call:.1f} | {call / base:.1f}x |")
        print(lines[-1], flush=True)
    return lines


def study_rows(trials: int) -> list[str]:
    s = wrist_study.SETTINGS
    lines = ["", f"## B. The wrist study's `mf`, {trials} trials (seed 0)", "",
             "| true weights | step 6 | weight error (mean ± s.d.) | mean weights | value "
             "error at w* (the study's check) | wall [s] |", "|---|---|---|---|---|---|"]
    for wt in WEIGHTS:
        for label, extra in (EVALUATIONS[0], EVALUATIONS[3]):
            summary, wall = timed_study("wrist", methods=["mf"], trials=trials, settings={
                "true_weights": wt, "model_free": {**s["model_free"], **extra}})
            m = summary["methods"]["mf"]
            lines.append(f"| {tuple(wt)} | {label} | {m['weight_error']['mean']:.3f} ± "
                         f"{m['weight_error']['std']:.3f} | "
                         f"{tuple(np.round(m['weights']['mean'], 3).tolist())} | "
                         f"{m['value_error_true_weights']['mean']:.3f} | {wall:.0f} |")
            print(lines[-1], flush=True)
    return lines


def pendulum_rows(draws: int = 6, samples: int = 600) -> list[str]:
    plant = pendulum()
    ve = feature_expectations(expert_demonstrations(plant, BASIS, W_TRUE, STARTS, DT, N),
                              BASIS)
    lo, hi = np.array([-1.1, -7.0]), np.array([1.3, 16.0])  # new_plant_mf.py's first box
    lines = ["", f"## C. The README's pendulum, true weights {tuple(W_TRUE.tolist())}, "
             f"{draws} draws of {samples} Halton transitions (box to q = 1.3 rad)", "",
             "| policy ridge | step 6 | weight error | mean weights | oracle - expert at w* "
             "| policy gap at w* |", "|---|---|---|---|---|---|"]
    for ridge in (1e-2, 1e-3):
        for label, extra in (EVALUATIONS[0], EVALUATIONS[3]):
            errs, ws, devs, gaps = [], [], [], []
            for seed in range(draws):
                data = auxiliary_transitions(plant, DT, samples, np.random.default_rng(seed),
                                             state_box=(lo, hi), design="halton")
                basis = QuadraticInControls(GaussianGrid((lo, hi), 6), 1,
                                            control_scale=(-2.0, 2.0),
                                            control_state_basis=GaussianGrid((lo, hi), (4, 3)))
                oracle = ModelFreeOracle(data, BASIS, basis, STARTS, N, (-2.0, 2.0),
                                         ridge=ridge, **extra)
                r = mwal(oracle, ve, ranges=BASIS.scales, cycle_tol=1e-3, max_iterations=150)
                errs.append(np.linalg.norm(r.weights - W_TRUE))
                ws.append(r.weights)
                check = greedy_policy_check(oracle, plant, W_TRUE, expert_values=ve)
                devs.append((check.estimated - ve) / BASIS.scales)
                gaps.append(check.policy_gap)
            lines.append(f"| {ridge:g} | {label} | {np.mean(errs):.3f} ± {np.std(errs):.3f} | "
                         f"{tuple(np.round(np.mean(ws, axis=0), 3).tolist())} | {signed(devs)} "
                         f"| {signed(gaps)} |")
            print(lines[-1], flush=True)
    return lines


def main() -> None:
    args = arguments(__doc__, "benchmarks/results/wrist_path_values.md", draws=20, trials=20)
    lines = oracle_rows(args.draws) + study_rows(args.trials) + pendulum_rows()
    write_results(args.out, "Step 6 by the predicted path against LSTDf",
                  "wrist_path_values.py", INTRO + ".", lines)


if __name__ == "__main__":
    main()
