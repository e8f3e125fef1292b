"""MWAL's ``max_log_step`` (a trust region on the adaptive rule's steps), measured.

Where ``v(w)`` barely moves with ``w``, the adaptive rule's cap ``eta_max = 30`` on the
per-feature step crawls; a large ``eta_max`` alone overshoots to a vertex of the simplex.
Peers in the same run:

- the README's pendulum with its true model (model-based MWAL, ``benchmarks/new_plant_mf.py``'s
  task) at four true weights: the default, ``eta_max=1e4`` with ``max_log_step=1``, and
  ``eta_max=3000`` alone; iterations, weight error, status, time;
- a flat ellipse, ``v(w) = argmin w . v`` over axes ``diag(2, 1, 0.01)`` (``v`` moves 100x
  less along one axis; ``tests/test_mwal.py``'s): the same rules and a tighter bound, with
  the largest log-change of a weight per iteration (at most ``2 max_log_step``: the clip,
  then the normalisation's shift);
- the wrist study's model-free method (``mfal study wrist --methods mf``) with the default,
  the trust region and ``eta_max=1e4`` alone, ``--trials`` trials at each of the study's
  three true weights: does it move the study's weight error, and does the clip bind?
  With ``--sensors`` also the sensor study (10 trials, seven channel sets, several
  minutes): its Table II deviations under both rules.

    python benchmarks/mwal_trust_region.py [--trials 50] [--sensors] [--out FILE.md]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mfal import feature_expectations, mwal
from mfal.model_based import ModelBasedOracle, expert_demonstrations
from new_plant_mf import BASIS, DT, N, STARTS, pendulum
from studies.wrist import SETTINGS
from timing import commit, timed_study

TRUE_WEIGHTS = ([0.6, 0.02, 0.38], [0.5, 0.03, 0.47], [0.3, 0.1, 0.6], [0.2, 0.05, 0.75])
WRIST_WEIGHTS = ([0.5, 0.03, 0.47], [0.45, 0.03, 0.52], [0.6, 0.03, 0.37])
RULES = (("default (eta_max 30)", {}),
         ("eta_max 1e4, max_log_step 1", {"eta_max": 1e4, "max_log_step": 1.0}),
         ("eta_max 3000 alone", {"eta_max": 3000.0}))


def pendulum_rows() -> list[str]:
    plant = pendulum()
    lines = ["## The README's pendulum, true model (model-based MWAL, tol 1e-6, at most 2000 "
             "iterations)", "", "| true weights | rule | iterations | status | learnt weights "
             "| weight error | time [s] |", "|---|---|---|---|---|---|---|"]
    for wt in TRUE_WEIGHTS:
        ve = feature_expectations(expert_demonstrations(plant, BASIS, wt, STARTS, DT, N), BASIS)
        oracle = ModelBasedOracle(plant, BASIS, STARTS, DT, N)
        for label, kw in RULES:
            t = time.perf_counter()
            r = mwal(oracle, ve, ranges=BASIS.scales, max_iterations=2000, **kw)
            lines.append(f"| {tuple(wt)} | {label} | {r.iterations} | {r.status} | "
                         f"{tuple(np.round(r.weights, 4).tolist())} | "
                         f"{np.linalg.norm(r.weights - wt):.2e} | {time.perf_counter() - t:.2f} |")
    return lines


def ellipse_rows() -> list[str]:
    center, M = np.array([1.0, 2.0, 3.0]), np.diag([2.0, 1.0, 0.01])

    def oracle(w):  # argmin over an ellipse of w . v (tests/test_mwal.py's), flat along w3
        w = np.asarray(w, float)
        return center - M @ w / np.sqrt(w @ M @ w)

    w_true = np.array([0.5, 0.3, 0.2])
    ve = oracle(w_true)
    lines = ["", "## A flat ellipse: `v(w)` minimises `w . v` over an ellipse of axes "
             "diag(2, 1, 0.01) (tol 1e-10)", "",
             "| rule | iterations | weight error | largest log-change of a weight per "
             "iteration |", "|---|---|---|---|"]
    for label, kw in RULES + (("eta_max 1e4, max_log_step 0.1",
                               {"eta_max": 1e4, "max_log_step": 0.1}),
                              ("eta_max 1e4 alone", {"eta_max": 1e4})):
        r = mwal(oracle, ve, max_iterations=5000, tol=1e-10, **kw)
        step = np.max(np.abs(np.diff(np.log(r.history["weights"]), axis=0)))
        lines.append(f"| {label} | {r.iterations} | {np.linalg.norm(r.weights - w_true):.1e} "
                     f"| {step:.3f} |")
    return lines


def wrist_rows(trials: int) -> list[str]:
    lines = ["", f"## The wrist study's `mf`, {trials} trials (seed 0)", "",
             "`eta_max 1e4 alone` shows whether the clip binds: where it equals the default, "
             "the steps never grew past the default's cap.", "",
             "| true weights | rule | weight error (mean ± s.d.) | median MWAL iterations "
             "| wall [s] |", "|---|---|---|---|---|"]
    rules = RULES[:2] + (("eta_max 1e4 alone", {"eta_max": 1e4}),)
    for wt in WRIST_WEIGHTS:
        for label, kw in rules:
            s, wall = timed_study("wrist", methods=["mf"], trials=trials,
                                  settings={"true_weights": wt,
                                            "mwal": {**SETTINGS["mwal"], **kw}})
            e = s["methods"]["mf"]
            lines.append(f"| {tuple(wt)} | {label} | {e['weight_error']['mean']:.4f} ± "
                         f"{e['weight_error']['std']:.4f} | "
                         f"{np.median(e['iterations']['values']):.1f} | {wall:.1f} |")
    return lines


def sensor_rows() -> list[str]:
    from studies.sensors import SETTINGS as SENSORS

    lines = ["", "## The sensor study (10 trials, seed 0): max |mean w - mean w_(u1, u2, u3)|",
             "", "| rule | (u1, u2) | (u1, u3) | (u2, u3) | u1 | u2 | u3 | wall [s] |",
             "|---|---|---|---|---|---|---|---|"]
    for label, kw in RULES[:2]:
        s, wall = timed_study("sensors", trials=10,
                              settings={"mwal": {**SENSORS["mwal"], **kw}})
        m = s["methods"]
        ref = np.array(m["u1+u2+u3"]["weights"]["mean"])
        devs = [np.max(np.abs(np.array(m[c]["weights"]["mean"]) - ref))
                for c in ("u1+u2", "u1+u3", "u2+u3", "u1", "u2", "u3")]
        lines.append(f"| {label} | " + " | ".join(f"{d:.3f}" for d in devs) + f" | {wall:.0f} |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--sensors", action="store_true", help="also the sensor study (minutes)")
    ap.add_argument("--out", default="benchmarks/results/mwal_trust_region.md")
    args = ap.parse_args()
    lines = ["# MWAL's trust region (`max_log_step`)", "",
             f"Written by `benchmarks/mwal_trust_region.py` at `{commit()}`. Times are single "
             "runs under this run's load; they compare only within this file.", ""]
    lines += pendulum_rows() + ellipse_rows() + wrist_rows(args.trials)
    if args.sensors:
        lines += sensor_rows()
    with open(args.out, "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
