"""Planning on LSTD's predicted paths (``evaluation="plan"``) against the greedy policy, measured.

Peers in the same run, on the same draws of the auxiliary data:

- **A. The oracle at ``w*``** (issue 6's value error), ``--draws`` draws of the wrist
  study's 600 Halton transitions (seeds 0..draws-1): LSTDf (the default), the greedy
  policy's predicted path (LSTD's ridge 1e-4) and the plan (``mf_plan``'s settings, ridge
  1e-5).  Per row: the value
  error (``mean |v(w*) - expert| / range``), its split into the estimate's error against a
  rollout on the true wrist (the plan open-loop) and the rollout's gap to the expert
  (signed means, accuracy / velocity / effort), and the median time of one oracle call
  (3 per draw, cold: no earlier plan to start from) with its ratio to LSTDf's;
- **B. One MWAL run** (learning only, demonstrations prepared once): model-based with the
  true wrist, ``mf``, ``mf_plan`` and ``mf_plan`` with every call planned to convergence
  (``plan_warm_iterations=None``), interleaved, ``--repeats`` data draws; medians and ratios
  to the model-based run;
- **C. The wrist study's ``mf`` and ``mf_plan``** (``run_study``, ``--trials`` trials, seed
  0, each of three true weights): MWAL's weight error, mean weights, the study's own value
  check and MWAL's iterations;
- **D. ``mf_plan``'s cost against M and the horizon N** (``--repeats`` runs per case,
  interleaved; the N rows keep ``dt * N = 0.5 s``, so the expert changes with them):
  medians of one MWAL run and per MWAL iteration, ratios to the study's case;
- **E. ``mf_plan``'s warm budget** (``plan_warm_iterations``: None, 5, 10, 20), ``--trials``
  data draws at ``w*`` (seeds 0..trials-1), interleaved: MWAL's weight error, its
  iterations, L-BFGS-B's iterations per run and the run's time (median).

    python benchmarks/wrist_plan.py [--draws 20] [--trials 20] [--repeats 5] [--parts ABCD]
                                    [--out FILE.md]
    python benchmarks/wrist_plan.py --parts E --out benchmarks/results/wrist_plan_budget.md
"""

from __future__ import annotations

import json
import time

import numpy as np

from mfal import mwal
from mfal.model_based import ModelBasedOracle
from mfal.model_based_check import greedy_policy_check
from models import wrist
from studies import wrist as wrist_study
from timing import arguments, timed_study, write_results
from wrist_path_values import INTRO, WEIGHTS, signed

S = wrist_study.SETTINGS
PLAN = {k: v for k, v in S["model_free_plan"].items() if k != "mwal"}
ORACLES = (("LSTDf (default)", {}),
           ("greedy policy's predicted path (ridge 1e-4)", {"evaluation": "path",
                                                      "evaluation_ridge": 1e-4}),
           ("plan on the predicted paths (ridge 1e-5)", PLAN))


def oracle_rows(draws: int) -> list[str]:
    _, ve = wrist_study.demonstrations(json.dumps(S, sort_keys=True))
    plant, w = wrist(), S["true_weights"]
    lines = [f"## A. The oracle at w* = {tuple(w)}, {draws} draws", "",
             "| oracle | value error (mean ± s.d.) | estimate − rollout | rollout − expert | "
             "call [ms] | call / LSTDf's |", "|---|---|---|---|---|---|"]
    rows = {label: ([], [], [], []) for label, _ in ORACLES}
    for seed in range(draws):  # interleaved: each draw's oracles one after the other
        for label, extra in ORACLES:
            errs, evals, gaps, times = rows[label]
            oracle, _ = wrist_study.model_free_setup(S, np.random.default_rng(seed),
                                                     {**S["model_free"], **extra})
            for _ in range(3):
                oracle.last = None  # cold: the plan starts from the greedy path alone
                t = time.perf_counter()
                oracle(w)
                times.append(time.perf_counter() - t)
            check = greedy_policy_check(oracle, plant, w, expert_values=ve)
            evals.append(check.evaluation_error)
            gaps.append(check.policy_gap)
            errs.append(np.mean(np.abs(check.evaluation_error + check.policy_gap)))
    base = float(np.median(rows[ORACLES[0][0]][3]))
    for label, (errs, evals, gaps, times) in rows.items():
        call = float(np.median(times))
        lines.append(f"| {label} | {np.mean(errs):.3f} ± {np.std(errs):.3f} | {signed(evals)} "
                     f"| {signed(gaps)} | {1e3 * call:.1f} | {call / base:.1f}x |")
        print(lines[-1], flush=True)
    return lines


def study_rows(trials: int) -> list[str]:
    lines = ["", f"## C. The wrist study's `mf` and `mf_plan`, {trials} trials (seed 0)", "",
             "| true weights | method | weight error (mean ± s.d.) | median | mean weights | "
             "value error at w* (the study's check) | MWAL iterations (median) | wall [s] |",
             "|---|---|---|---|---|---|---|---|"]
    for wt in WEIGHTS:
        summary, wall = timed_study("wrist", methods=["mf", "mf_plan"], trials=trials,
                                    settings={"true_weights": wt})
        for name in ("mf", "mf_plan"):
            m = summary["methods"][name]
            err = m["weight_error"]
            lines.append(f"| {tuple(wt)} | {name} | {err['mean']:.3f} ± {err['std']:.3f} | "
                         f"{np.median(err['values']):.3f} | "
                         f"{tuple(np.round(m['weights']['mean'], 3).tolist())} | "
                         f"{m['value_error_true_weights']['mean']:.3f} | "
                         f"{np.median(m['iterations']['values']):.0f} | {wall:.0f} |")
            print(lines[-1], flush=True)
    return lines


def learn(settings: dict, make, mwal_options: dict) -> tuple[float, int]:
    """Wall time [s] of ``make()`` (an oracle) and one MWAL run on it; MWAL's iterations."""
    _, ve = wrist_study.demonstrations(json.dumps(settings, sort_keys=True))  # untimed
    basis = wrist_study.basis_from(settings)
    t = time.perf_counter()
    res = mwal(make(), ve, ranges=basis.scales, **{**settings["mwal"], **mwal_options})
    return time.perf_counter() - t, res.iterations


def model_free(settings: dict, seed: int, extra: dict):
    """A maker of the trial's model-free oracle (its data drawn with ``seed``)."""
    return lambda: wrist_study.model_free_setup(settings, np.random.default_rng(seed),
                                                {**settings["model_free"], **extra})[0]


def run_rows(repeats: int) -> list[str]:
    demos, _ = wrist_study.demonstrations(json.dumps(S, sort_keys=True))

    def model_based():
        return ModelBasedOracle(wrist(), wrist_study.basis_from(S), demos.start_states,
                                S["dt"], S["horizon"], solver=S["solver"],
                                warm_start=S.get("mb_warm_start", False))

    runs = {"model-based (ILQG + rollouts, true wrist)": [], "mf (greedy policy, LSTDf)": [],
            "mf_plan (plan on the predicted paths; warm calls <= 10 L-BFGS-B iterations)": [],
            "mf_plan, every call to convergence (plan_warm_iterations None)": []}
    for r in range(repeats):
        (mb, mf, plan, full) = runs.values()
        mb.append(learn(S, model_based, {}))
        mf.append(learn(S, model_free(S, r, {}), {}))
        plan.append(learn(S, model_free(S, r, PLAN), S["model_free_plan"]["mwal"]))
        full.append(learn(S, model_free(S, r, {**PLAN, "plan_warm_iterations": None}),
                          S["model_free_plan"]["mwal"]))
    lines = ["", f"## B. One MWAL run, medians of {repeats} interleaved runs (data seeds "
             f"0..{repeats - 1}; oracle construction included)", "",
             "| method | run [s] | MWAL iterations | per iteration [ms] | time ratio to MB |",
             "|---|---|---|---|---|"]
    base = float(np.median([t for t, _ in runs[next(iter(runs))]]))
    for label, rs in runs.items():
        t, it = float(np.median([t for t, _ in rs])), float(np.median([i for _, i in rs]))
        lines.append(f"| {label} | {t:.2f} | {it:.0f} | {1e3 * t / it:.1f} | {t / base:.2f} |")
        print(lines[-1], flush=True)
    return lines


def growth_rows(repeats: int) -> list[str]:
    cases = [(M, S["dt"], S["horizon"]) for M in (300, 600, 1200)]
    cases += [(600, dt, N) for dt, N in ((0.05, 10), (0.0125, 40))]
    runs = {c: [] for c in cases}
    for r in range(repeats):  # interleaved
        for M, dt, N in cases:
            s = {**S, "dt": dt, "horizon": N, "auxiliary": {**S["auxiliary"], "samples": M}}
            runs[(M, dt, N)].append(learn(s, model_free(s, r, PLAN),
                                          S["model_free_plan"]["mwal"]))
    lines = ["", f"## D. mf_plan's cost against M and the horizon N, medians of {repeats} "
             "interleaved runs", "", "| samples M | dt [s] | horizon N | run [s] | MWAL "
             "iterations | per iteration [ms] | run ratio | per-iteration ratio |",
             "|---|---|---|---|---|---|---|---|"]
    ref = runs[(600, S["dt"], S["horizon"])]
    ref_t, ref_per = np.median([t for t, _ in ref]), np.median([t / i for t, i in ref])
    for (M, dt, N), rs in runs.items():
        t, it = np.median([t for t, _ in rs]), np.median([i for _, i in rs])
        per = np.median([t / i for t, i in rs])
        lines.append(f"| {M} | {dt:g} | {N} | {t:.2f} | {it:.0f} | {1e3 * per:.1f} | "
                     f"{t / ref_t:.2f} | {per / ref_per:.2f} |")
        print(lines[-1], flush=True)
    return lines


def budget_rows(trials: int) -> list[str]:
    _, ve = wrist_study.demonstrations(json.dumps(S, sort_keys=True))
    scales, w_star = wrist_study.basis_from(S).scales, np.asarray(S["true_weights"])
    budgets = (None, 5, 10, 20)
    rows = {b: [] for b in budgets}
    for seed in range(trials):  # interleaved: each draw's budgets one after the other
        for b in budgets:
            t = time.perf_counter()
            oracle = model_free(S, seed, {**PLAN, "plan_warm_iterations": b})()
            spent = []

            def counted(w, oracle=oracle, spent=spent):
                v = oracle(w)
                spent.append(int(oracle.last.diagnostics["plan_iterations"].sum()))
                return v
            res = mwal(counted, ve, ranges=scales, **{**S["mwal"], **S["model_free_plan"]["mwal"]})
            rows[b].append((float(np.linalg.norm(res.weights - w_star)), res.iterations,
                            sum(spent), time.perf_counter() - t))
    lines = ["", f"## E. mf_plan's warm budget, {trials} data draws at w* = "
             f"{tuple(S['true_weights'])}", "",
             "| plan_warm_iterations | weight error (mean ± s.d.) | MWAL iterations (median) | "
             "L-BFGS-B iterations per run (median) | run [s] (median) |", "|---|---|---|---|---|"]
    for b, rs in rows.items():
        err, it, lb, t = (np.array(c, float) for c in zip(*rs))
        lines.append(f"| {b if b is not None else 'None (every call to convergence)'} | "
                     f"{err.mean():.4f} ± {err.std():.4f} | {np.median(it):.0f} | "
                     f"{np.median(lb):.0f} | {np.median(t):.2f} |")
        print(lines[-1], flush=True)
    return lines


def main() -> None:
    args = arguments(__doc__, "benchmarks/results/wrist_plan.md", draws=20, trials=20, repeats=5,
                     parts="ABCD")
    parts = {"A": lambda: oracle_rows(args.draws), "B": lambda: run_rows(args.repeats),
             "C": lambda: study_rows(args.trials), "D": lambda: growth_rows(args.repeats),
             "E": lambda: budget_rows(args.trials)}
    lines = [line for p in args.parts for line in parts[p]()]
    write_results(args.out, "Planning on LSTD's predicted paths against the greedy policy",
                  "wrist_plan.py", INTRO + ", on a shared 2-core machine.", lines)


if __name__ == "__main__":
    main()
