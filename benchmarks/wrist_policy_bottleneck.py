"""Issue 6: is MF-MWAL's weight error on the wrist set by LSTDf's evaluation or by the policy?

The model-free oracle does two things at each ``w``: LSPIf finds a greedy policy
(Algorithm 3 step 5) and LSTDf evaluates it (step 6).  This script separates
them by evaluating the *same* greedy policy three ways:

- ``LSTDf``: the study's oracle before 2026-12-14 (6 x 6 state grid x (1, u, u u^T), ridge 2e-2,
  uniform draws, MWAL without ``cycle_tol``);
- ``true``: rollouts on the true wrist (simulation only; the exact value of the policy);
- ``local-linear``: rollouts through a locally weighted linear regression (tricube
  weights, ``k`` nearest recorded transitions in the data box) of the recorded
  state changes.  That is a learnt local dynamics model built from the auxiliary
  data, so it is a diagnostic here, not a model-free estimator, and it is not
  part of :mod:`mfal`.

Part A (``DRAWS`` draws of M = 600, ``w*``): each evaluation's error against ``v*``
(the DMS optima), the policy's signed bias and its cost excess.
Part C (the same draws): where the policy loses its cost excess, step by step: the
advantage loss ``j_t + V*_{t+1}(x_{t+1}) - V*_t(x_t)`` along its true path, with
``V*_t`` the DMS optimum on the true wrist from the visited state over the remaining
steps (the losses add up to the excess exactly), and its first actions beside the
expert's.
Part B (``TRIALS`` trials of the wrist study's MF method, same seeds as
``mfal study wrist``): the MWAL weight error with each evaluation.

Run from the repository root: ``python benchmarks/wrist_policy_bottleneck.py [draws] [trials]``.
Writes ``benchmarks/results/wrist_policy_bottleneck.md``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parent
sys.path[:0] = [str(ROOT.parent), str(ROOT)]

import wrist_case as wc  # noqa: E402
from timing import Report  # noqa: E402

from mfal.model_free import ModelFreeOracle  # noqa: E402
from ocp import OCP, solve_dms  # noqa: E402
from studies.mf_setup import data_box  # noqa: E402

DRAWS = int(sys.argv[1]) if len(sys.argv) > 1 else 20
TRIALS = int(sys.argv[2]) if len(sys.argv) > 2 else 20
NEIGHBOURS = 20


class PolicyRollout:
    """``w -> v``: the oracle's greedy policy at ``w``, rolled out through ``step``."""

    def __init__(self, oracle: ModelFreeOracle, step, dt: float):
        self.oracle, self.step, self.dt = oracle, step, dt

    def __call__(self, weights) -> np.ndarray:
        self.oracle(weights)
        x = self.oracle.start_states.copy()
        xs, us = [x], []
        for t in range(self.oracle.horizon):
            u = self.oracle.action(t, x)
            x = self.step(x, u)
            xs.append(x)
            us.append(u)
        return self.oracle.cost_basis.evaluate(np.stack(xs, 1), np.stack(us, 1),
                                               self.dt).mean(axis=0)


def true_step(plant, dt: float, K: int):
    step = plant.discretize(dt).map(K)
    return lambda x, u: np.asarray(step(x.T, u.T)).T


def local_linear_step(data, k: int = NEIGHBOURS):
    """Next states by tricube-weighted local linear regression of recorded state changes."""
    lo, hi = data_box(data)
    scale = hi - lo
    Z = np.hstack([data.x, data.u]) / scale
    D = data.x_next - data.x
    tree = cKDTree(Z)
    slope_ridge = 1e-6 * np.diag([0.0] + [1.0] * Z.shape[1])

    def step(x, u):
        q = np.hstack([x, u]) / scale
        d, idx = tree.query(q, k)
        h = d.max(axis=1, keepdims=True) * (1 + 1e-4) + 1e-12
        wts = np.maximum(1 - (d / h) ** 3, 0) ** 3 + 1e-6
        A = np.concatenate([np.ones(idx.shape + (1,)), Z[idx] - q[:, None, :]], axis=2)
        AtW = np.swapaxes(A, 1, 2) * wts[:, None, :]
        coef = np.linalg.solve(AtW @ A + slope_ridge, AtW @ D[idx])
        return x + coef[:, 0, :]

    return step


def part_a(out) -> None:
    vstar = wc.optimal_values()
    c_star = float(vstar @ wc.W_STAR)
    err = {"LSTDf": [], "true": [], "local-linear": []}
    bias, excess = [], []
    for seed in range(DRAWS):
        rng = np.random.default_rng(seed)
        data = wc.transitions(600, rng)
        orc = ModelFreeOracle(data, wc.BASIS, wc.quadratic_grid(), wc.STARTS, wc.HORIZON,
                              wc.U_BOX, refine=0)
        err["LSTDf"].append(np.abs(orc(wc.W_STAR) - vstar) / wc.RANGES)
        v_true = PolicyRollout(orc, true_step(wc.PLANT, wc.DT, len(wc.STARTS)), wc.DT)(wc.W_STAR)
        v_ll = PolicyRollout(orc, local_linear_step(data), wc.DT)(wc.W_STAR)
        err["true"].append(np.abs(v_true - vstar) / wc.RANGES)
        err["local-linear"].append(np.abs(v_ll - vstar) / wc.RANGES)
        bias.append((v_true - vstar) / wc.RANGES)
        excess.append((float(v_true @ wc.W_STAR) - c_star) / abs(c_star))
    out(f"## A. The greedy policy at w*, {DRAWS} draws of M = 600 (seeds 0..{DRAWS - 1})\n")
    out(f"wrist_case setup (eps {wc.EPS}, w* = {wc.W_STAR.tolist()}), "
        f"v* = {np.round(vstar, 4).tolist()}; "
        "errors |v - v*| / range, mean over the 3 features (target <= 0.05).\n")
    out("| evaluation of the same policy | error vs v*: mean +- sd | per feature (mean) |")
    out("|---|---|---|")
    for name, e in err.items():
        e = np.array(e)
        out(f"| {name} | {e.mean(1).mean():.3f} +- {e.mean(1).std():.3f} | "
            f"{np.round(e.mean(0), 3).tolist()} |")
    b = np.array(bias)
    out(f"\nThe policy's true features minus v* (signed, / range): mean "
        f"{np.round(b.mean(0), 3).tolist()}, sd {np.round(b.std(0), 3).tolist()} "
        "(accuracy, velocity = -qdot(T), effort).  Its true cost under w* exceeds the "
        f"optimum by {100 * np.mean(excess):.1f} % +- {100 * np.std(excess):.1f} % of |w* . v*|.\n")


def cost_to_go(x, t: int) -> float:
    """``V*_t(x)`` under ``w*``: the DMS optimum over the remaining steps (simulation only)."""
    N = wc.HORIZON
    if t == N:
        return float(wc.BASIS.terminal_values(x[None])[0] @ wc.W_STAR[:wc.BASIS.n_terminal])
    return float(solve_dms(OCP(wc.PLANT, wc.BASIS, wc.W_STAR, x, wc.DT, N - t)).cost)


def part_c(out) -> None:
    step = wc.PLANT.discretize(wc.DT)
    N, nt = wc.HORIZON, wc.BASIS.n_terminal
    losses, first = [], []
    for seed in range(DRAWS):
        rng = np.random.default_rng(seed)
        orc = ModelFreeOracle(wc.transitions(600, rng), wc.BASIS, wc.quadratic_grid(),
                              wc.STARTS, N, wc.U_BOX, refine=0)
        orc(wc.W_STAR)
        loss = np.zeros((len(wc.STARTS), N))
        for k, x in enumerate(wc.STARTS):
            V = cost_to_go(x, 0)
            for t in range(N):
                u = orc.action(t, x[None])[0]
                x_next = np.asarray(step(x, u)).ravel()
                j = wc.DT * float(wc.BASIS.running_values(x[None], u[None], x_next[None],
                                                          wc.DT)[0] @ wc.W_STAR[nt:])
                V_next = cost_to_go(x_next, t + 1)
                loss[k, t] = j + V_next - V
                x, V = x_next, V_next
                if t == 0:
                    first.append(u)
        losses.append(loss.mean(axis=0))
    mean = np.mean(losses, axis=0)
    _, U = wc.expert_trajectories()
    out(f"## C. Where the policy loses, {DRAWS} draws (advantage loss against DMS's "
        "cost-to-go)\n")
    out("| steps | 0-4 | 5-9 | 10-14 | 15-19 | 20-24 | total |")
    out("|---|---|---|---|---|---|---|")
    blocks = mean.reshape(5, -1).sum(axis=1)
    out("| loss (mean over starts and draws) | " + " | ".join(f"{b:.4f}" for b in blocks)
        + f" | {mean.sum():.4f} |")
    out("| share | " + " | ".join(f"{b / mean.sum():.2f}" for b in blocks) + " | 1 |")
    f = np.array(first)
    out(f"\nFirst action u_0 (mean over starts and draws): {np.round(f.mean(axis=0), 2).tolist()} "
        f"(sd {np.round(f.std(axis=0), 2).tolist()}); the expert's: "
        f"{np.round(U[:, 0].mean(axis=0), 2).tolist()}.\n")


def part_b(out) -> None:
    S, demos, _, _ = wc.study_case()
    wt = np.array(S["true_weights"])
    errors = {"LSTDf (study, before 2026-12-14)": [], "true": [], "local-linear": []}
    times = {k: [] for k in errors}
    for trial in range(TRIALS):
        plant, data, orc = wc.study_trial(trial, model_free=wc.STUDY_MF_BEFORE)
        K = len(demos.start_states)
        oracles = {"LSTDf (study, before 2026-12-14)": orc,
                   "true": PolicyRollout(orc, true_step(plant, S["dt"], K), S["dt"]),
                   "local-linear": PolicyRollout(orc, local_linear_step(data), S["dt"])}
        for name, o in oracles.items():
            t0 = time.perf_counter()
            r = wc.study_mwal(o)
            times[name].append(time.perf_counter() - t0)
            errors[name].append(float(np.linalg.norm(r.weights - wt)))
    out(f"## B. MF-MWAL weight error, {TRIALS} trials of the wrist study's MF method\n")
    out("The study's settings before 2026-12-14 (6 x 6 grid for both parts, ridge 2e-2, uniform "
        "draws, MWAL without `cycle_tol`) and trial seeds (seed 0); only the oracle's "
        "evaluation step differs.  Target <= 0.05 (paper 0.033 +- 0.021).\n")
    out("| evaluation | weight error: mean +- sd | median | run [s], median |")
    out("|---|---|---|---|")
    for name, e in errors.items():
        out(f"| {name} | {np.mean(e):.3f} +- {np.std(e):.3f} | {np.median(e):.3f} | "
            f"{np.median(times[name]):.2f} |")


def main() -> None:
    out = Report(ROOT / "results" / "wrist_policy_bottleneck.md")
    out("# Wrist: the greedy policy, not LSTDf, limits MF-MWAL (issue 6)\n")
    part_a(out)
    part_c(out)
    part_b(out)
    out.save()


if __name__ == "__main__":
    main()
