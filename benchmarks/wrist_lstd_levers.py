"""Issue 6: where LSTDf's error on the wrist builds up, and two levers aimed at it.

For each of ``DRAWS`` draws of M = 600 auxiliary transitions (the study's oracle
before 2026-12-14: 6 x 6 Gaussian state grid times (1, u, u u^T), ridge 2e-2), LSPIf at
``w*`` gives a greedy policy; it is rolled out on the true wrist (Monte Carlo, simulation
only) and its LSTDf values are compared with those rollouts.

1. **Along the path.** The one-step Bellman residual of the fitted effort values on
   the policy's *true* trajectory, ``Q_t(x_t, u_t) - j_t - Q_{t+1}(x_{t+1}, u_{t+1})``,
   per step: how the error of ``V_0`` is made up.
2. **Action-weighted LSTDf.** Each backup's regression weights sample ``m`` by
   ``exp(-|u_m - pi_t(x_m)|^2 / 2 s^2)`` (actions scaled to the box), so that ``Q_t``
   is fitted where the policy acts.
3. **Finer bumps near the start states** (which the learner may use): a local grid of
   Gaussian bumps added to the 6 x 6 grid.

Run from the repository root: ``python benchmarks/wrist_lstd_levers.py [draws]``.
Writes ``benchmarks/results/wrist_lstd_levers.md``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import scipy.linalg

ROOT = Path(__file__).resolve().parent
sys.path[:0] = [str(ROOT.parent), str(ROOT)]

import wrist_case as wc  # noqa: E402

from mfal.greedy import GreedyStep  # noqa: E402
from mfal.model_free import ModelFreeOracle  # noqa: E402
from mfal.product_basis import GaussianGrid, QuadraticInControls  # noqa: E402

DRAWS = int(sys.argv[1]) if len(sys.argv) > 1 else 20
SIGMAS = (0.15, 0.3, 0.5)
LOCAL = {"3x3, q in [-0.5, 0.5], qdot in [-4, 4]": ([-0.5, -4.0], [0.5, 4.0], 3),
         "3x3, q in [-1.4, 0.5], qdot in [-6, 4]": ([-1.4, -6.0], [0.5, 4.0], 3),
         "4x4, q in [-1.4, 0.5], qdot in [-6, 4]": ([-1.4, -6.0], [0.5, 4.0], 4)}


class GridWithLocalBumps(GaussianGrid):
    """The 6 x 6 grid plus a finer grid of bumps over a sub-box (width 1 x its spacing)."""

    def __init__(self, scale, local_lo, local_hi, local_points):
        super().__init__(scale, 6, 1.0)
        lo, hi = np.asarray(scale[0], float), np.asarray(scale[1], float)
        a = 2 * (np.asarray(local_lo) - lo) / (hi - lo) - 1
        b = 2 * (np.asarray(local_hi) - lo) / (hi - lo) - 1
        axes = [np.linspace(a[i], b[i], local_points) for i in range(2)]
        self.local = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 2)
        self.local_bandwidth = (b - a) / (local_points - 1)
        self.size += len(self.local)

    def _features(self, zs):
        d2 = np.sum(((zs[:, None, :] - self.local[None]) / self.local_bandwidth) ** 2, axis=2)
        return np.hstack([super()._features(zs), np.exp(-0.5 * d2)])


def oracle(seed: int, state_basis=None) -> ModelFreeOracle:
    rng = np.random.default_rng(seed)
    data = wc.transitions(600, rng)
    basis = (wc.quadratic_grid() if state_basis is None
             else QuadraticInControls(state_basis, 2, control_scale=wc.U_BOX))
    return ModelFreeOracle(data, wc.BASIS, basis, wc.STARTS, wc.HORIZON, wc.U_BOX, refine=0)


def weighted_lstd(orc: ModelFreeOracle, sigma: float) -> np.ndarray:
    """LSTDf of the last policy with each backup weighted towards the policy's actions."""
    L, policy = orc.lspi, orc.last.policy
    R, Hc = orc.running_costs, orc.terminal_costs
    N, n = L.horizon, L.basis.size
    own = GreedyStep(L.basis, L.x, L.lower, L.upper, **L.greedy_options)
    penalty = np.full(n, L.ridge)
    penalty[list(getattr(L.basis, "unpenalised", ()))] = 0.0

    def fit(t, targets):
        d2 = np.sum(((L.u - own(policy.theta[t])[0]) / (L.upper - L.lower)) ** 2, axis=1)
        weighted = L.Phi * np.exp(-0.5 * d2 / sigma**2)[:, None]
        A = L.Phi.T @ weighted
        A[np.diag_indices_from(A)] += penalty * np.trace(A) / n
        return scipy.linalg.cho_solve(scipy.linalg.cho_factor(A), weighted.T @ targets)

    theta = fit(N - 1, R + Hc)
    for t in range(N - 2, -1, -1):
        theta = fit(t, R + L._next_values(policy, t, theta, slice(None)))
    return (policy.start_features @ theta).mean(axis=0)


def path_residuals(orc: ModelFreeOracle) -> tuple[np.ndarray, float]:
    """Per-step effort residual on the policy's true path (mean over starts), and V_0's error."""
    _, theta = orc.lspi.evaluate(orc.last.policy, orc.running_costs, orc.terminal_costs)
    step = wc.PLANT.discretize(wc.DT).map(len(wc.STARTS))
    x, xs, us = wc.STARTS.copy(), [wc.STARTS.copy()], []
    for t in range(wc.HORIZON):
        u = orc.action(t, x)
        x = np.asarray(step(x.T, u.T)).T
        xs.append(x)
        us.append(u)
    N, effort = wc.HORIZON, wc.BASIS.size - 1
    run = np.stack([wc.BASIS.running_values(xs[t], us[t], xs[t + 1], wc.DT)[:, 0] * wc.DT
                    for t in range(N)], 1)
    fitted = np.stack([orc.lspi.basis(xs[t], us[t]) @ theta[t][:, effort] for t in range(N)], 1)
    nxt = np.concatenate([fitted[:, 1:], np.zeros((len(wc.STARTS), 1))], 1)
    return (fitted - run - nxt).mean(axis=0), float((fitted[:, 0] - run.sum(1)).mean())


def row(label, v, mc, vstar) -> str:
    e_mc, e_v = (v - mc) / wc.RANGES, np.abs(v - vstar) / wc.RANGES
    return (f"| {label} | {e_v.mean(1).mean():.3f} +- {e_v.mean(1).std():.3f} "
            f"| {np.round(e_mc.mean(0), 3).tolist()} | {np.round(e_mc.std(0), 3).tolist()} "
            f"| {np.abs(e_mc).mean():.3f} |")


def main() -> None:
    vstar = wc.optimal_values()
    v, mc, wv, resid, v0 = [], [], {s: [] for s in SIGMAS}, [], []
    for seed in range(DRAWS):
        orc = oracle(seed)
        v.append(orc(wc.W_STAR))
        mc.append(wc.rollout_values(orc))
        for s in SIGMAS:
            wv[s].append(weighted_lstd(orc, s))
        r, e = path_residuals(orc)
        resid.append(r)
        v0.append(e)
    v, mc, resid = np.array(v), np.array(mc), np.array(resid)
    lines = ["# Wrist: LSTDf's error along the policy's path, and two levers (issue 6)", "",
             f"{DRAWS} draws of M = 600 (seeds 0..{DRAWS - 1}), the study's oracle before "
             "2026-12-14 (6 x 6 grid for both parts, ridge 2e-2, uniform draws) at "
             f"w* = {wc.W_STAR.tolist()}, eps = {wc.EPS:g}. `vs v*`: range-normalised error of "
             "v(w*) against the DMS optima (mean over features); `LSTDf - MC`: signed, "
             "range-normalised, against rollouts of the same greedy policy on the true wrist "
             "(accuracy, velocity, effort).", "",
             "| setting | vs v* | LSTDf - MC: mean | sd | mean abs |", "|---|---|---|---|---|",
             row("default", v, mc, vstar)]
    for s in SIGMAS:
        lines.append(row(f"action-weighted LSTDf, s = {s}", np.array(wv[s]), mc, vstar))
    for label, (lo, hi, pts) in LOCAL.items():
        vl, mcl = [], []
        for seed in range(DRAWS):
            orc = oracle(seed, GridWithLocalBumps(wc.STATE_BOX, lo, hi, pts))
            vl.append(orc(wc.W_STAR))
            mcl.append(wc.rollout_values(orc))
        lines.append(row(f"+ local bumps {label}", np.array(vl), np.array(mcl), vstar))
        print(lines[-1], flush=True)
    signs = np.sign(resid[:, :20]).mean(axis=1)
    lines += ["", "## The effort value's error along the path (default setting)", "",
              "Mean over draws of |residual| per step t = 0..24 (effort is 1 range unit): "
              f"{np.round(np.abs(resid).mean(0), 3).tolist()}.", "",
              f"V_0's effort error (fitted minus the path's true effort): mean "
              f"{np.mean(v0):+.3f}, sd {np.std(v0):.3f}; the residuals of steps 0-19 sum to "
              f"{np.round(resid[:, :20].sum(1), 3).tolist()} per draw; the agreement of their "
              f"signs, |mean sign| over those 20 steps, has median "
              f"{np.median(np.abs(signs)):.2f} over the draws (1: all one sign, 0.2 for "
              "independent signs)."]
    (ROOT / "results" / "wrist_lstd_levers.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
