"""Issue 6's LQR goal: planning on LSTD's predicted paths (``mf_plan_300``) at M = 300 against
Table I's M = 900, with its levers and its cost beside the study's other methods.

- **A. Accuracy** (``--trials`` trials, seeds 0..trials-1, the LQR study's settings): MWAL's
  weight error and the study's value error for ``mf_plan_300`` as the study runs it, with
  its ridge, its grid's linear terms and M changed one at a time;
- **B. One MWAL run**, medians of ``--repeats`` interleaved runs (demonstrations cached, data
  drawn inside): ``mb_correct`` (ILQG, true point mass), ``mf_laplacian_300`` (the paper's
  learner) and ``mf_plan_300``, with ratios to ``mb_correct``.

    python benchmarks/lqr_plan.py [--trials 20] [--repeats 5] [--out FILE.md]
"""

from __future__ import annotations

import time

import numpy as np

from studies import lqr
from timing import arguments, write_results

S = lqr.SETTINGS
CASES = (("the study's (ridge 1e-9, grid with linear terms, M = 300)", {}),
         ("evaluation_ridge 1e-7", {"evaluation_ridge": 1e-7}),
         ("evaluation_ridge 1e-5", {"evaluation_ridge": 1e-5}),
         ("bumps only (linear=False), ridge 1e-5", {"linear": False, "evaluation_ridge": 1e-5}),
         ("bumps only (linear=False), ridge 1e-3", {"linear": False, "evaluation_ridge": 1e-3}),
         ("M = 150", {"samples": 150}),
         ("M = 900", {"samples": 900}))


def accuracy_rows(trials: int) -> list[str]:
    lines = ["## A. Accuracy, " f"{trials} trials (paper, Laplacian at M = 900: weight error "
             f"{lqr.PAPER_TABLE['mf_laplacian_900'][1]}, value error "
             f"{lqr.PAPER_TABLE['mf_laplacian_900'][0]}, x 1e-3)", "",
             "| case | weight error (mean ± s.d.) | max | value error x 1e-3 | MWAL iterations "
             "(median) |", "|---|---|---|---|---|"]
    for label, change in CASES:
        settings = {**S, "plan": {**S["plan"], **change}}
        out = [lqr.mf_plan_300(settings, np.random.default_rng(seed))["metrics"]
               for seed in range(trials)]
        err = np.array([m["weight_error"] for m in out])
        val = np.array([m["value_error"] for m in out])
        lines.append(f"| {label} | {err.mean():.2e} ± {err.std():.1e} | {err.max():.1e} | "
                     f"{1e3 * val.mean():.2f} | {np.median([m['iterations'] for m in out]):.0f} |")
        print(lines[-1], flush=True)
    return lines


def speed_rows(repeats: int) -> list[str]:
    methods = (("mb_correct", lqr.mb_correct), ("mf_laplacian_300", lqr.STUDY.methods[
        "mf_laplacian_300"]), ("mf_plan_300", lqr.mf_plan_300))
    for _, method in methods:  # warm: demonstrations, compiled solvers
        method(S, np.random.default_rng(0))
    times = {name: [] for name, _ in methods}
    for seed in range(repeats):
        for name, method in methods:
            t = time.perf_counter()
            method(S, np.random.default_rng(seed))
            times[name].append(time.perf_counter() - t)
    base = float(np.median(times["mb_correct"]))
    lines = [f"## B. One MWAL run, medians of {repeats} interleaved runs", "",
             "| method | run [ms] | ratio to mb_correct |", "|---|---|---|"]
    for name, _ in methods:
        t = float(np.median(times[name]))
        lines.append(f"| {name} | {1e3 * t:.1f} | {t / base:.2f}x |")
        print(lines[-1], flush=True)
    return lines


def main() -> None:
    args = arguments(__doc__, "benchmarks/results/lqr_plan.md", trials=20, repeats=5)
    lines = accuracy_rows(args.trials) + [""] + speed_rows(args.repeats)
    write_results(args.out, "Planning on LSTD's predicted paths on LQR (Table I's case)",
                  "lqr_plan.py", "Weight errors ||w - w*||; the value error is the study's "
                  "(||v_k - v*(w_k)|| averaged over MWAL's iterates, v* from Riccati, "
                  "unconstrained). Times on a shared 2-core machine.", lines)


if __name__ == "__main__":
    main()
