"""Does the wrist's model-free learner carry over to a new plant?  The README's pendulum.

The README's damped pendulum (a plant the studies never see) swings from -20..20 deg at rest
to 60 deg under the hitting cost (``Z = 0.01``, ``eps = 0.15``, as the wrist study) with true
weights ``(0.3, 0.1, 0.6)``, N = 25 steps of 0.02 s.  Peers in the same run, on the same
demonstrations: model-based MWAL with the true pendulum, and model-free MWAL (600 uniform
transitions over a box around the demonstrations, the wrist's basis family:
``QuadraticInControls`` with a value grid and a grid for the control terms, ridge 1e-2).
Per row: MWAL's weight error, and at the true weights the oracle's values and its greedy
policy rolled out on the true pendulum (``mfal.model_based_check.greedy_policy_check``),
against the expert's (range-normalised, signed).

    python benchmarks/new_plant_mf.py [--draws 6] [--out benchmarks/results/new_plant_mf.md]
"""

from __future__ import annotations

import argparse
import time

import casadi as ca
import numpy as np

from mfal import ModelFreeOracle, Transitions, feature_expectations, mwal
from mfal.model_based import ModelBasedOracle, expert_demonstrations
from mfal.model_based_check import greedy_policy_check
from mfal.product_basis import GaussianGrid, QuadraticInControls
from models import Plant
from ocp import hitting_basis

W_TRUE = np.array([0.3, 0.1, 0.6])
DT, N, M = 0.02, 25, 600
STARTS = np.array([[np.deg2rad(a), 0.0] for a in (-20, -10, 0, 10, 20)])
BASIS = hitting_basis(target=np.deg2rad(60), Z=0.01, eps=0.15)
MWAL = {"ranges": BASIS.scales, "cycle_tol": 1e-3, "max_iterations": 150}
# the demonstrations span q in [-0.96, 1.02] rad, qdot in [-6.2, 12.5] rad/s
ROWS = [  # (label, state box, value grid, control-terms grid)
    ("wrist's grids (6; 4 x 3), box to q = 1.3 rad (74 deg)", ([-1.1, -7.0], [1.3, 16.0]), 6,
     (4, 3)),
    # the policy above overshoots beyond the box's top
    ("wrist's grids, box to q = 1.6 rad (92 deg)", ([-1.1, -7.0], [1.6, 16.0]), 6, (4, 3)),
    ("value grid 8, control grid 6 x 4, box to q = 1.6", ([-1.1, -7.0], [1.6, 16.0]), 8, (6, 4)),
]


def pendulum() -> Plant:
    """The README's pendulum."""
    q, qdot, tau = ca.SX.sym("q"), ca.SX.sym("qdot"), ca.SX.sym("tau")
    g, l, m, d = 9.81, 0.3, 0.5, 0.02              # m/s^2, m, kg, N m s/rad
    rhs = ca.vertcat(qdot, (tau - d * qdot - m * g * l * ca.sin(q)) / (m * l**2))
    return Plant("pendulum", ca.vertcat(q, qdot), tau, rhs, control_bounds=(-2.0, 2.0))


def model_free_row(plant, ve, box, points, u_points, draws) -> dict:
    lo, hi = (np.asarray(b, float) for b in box)
    errs, oracle_dev, policy_dev, times, finals = [], [], [], [], []
    step = plant.discretize(DT).map(M)
    for seed in range(draws):
        rng = np.random.default_rng(seed)
        x = lo + rng.random((M, 2)) * (hi - lo)
        u = rng.uniform(-2.0, 2.0, (M, 1))
        data = Transitions(x, u, np.array(step(x.T, u.T)).T, DT)
        value_basis = QuadraticInControls(GaussianGrid((lo, hi), points), 1,
                                          control_scale=(-2.0, 2.0),
                                          control_state_basis=GaussianGrid((lo, hi), u_points))
        t0 = time.perf_counter()  # the oracle's set-up (its factorisation) and MWAL
        oracle = ModelFreeOracle(data, BASIS, value_basis, STARTS, N, (-2.0, 2.0), ridge=1e-2)
        result = mwal(oracle, ve, **MWAL)
        times.append(time.perf_counter() - t0)
        errs.append(float(np.linalg.norm(result.weights - W_TRUE)))
        check = greedy_policy_check(oracle, plant, W_TRUE, expert_values=ve)
        oracle_dev.append((check.estimated - ve) / BASIS.scales)
        policy_dev.append(check.policy_gap)
        finals.append(np.rad2deg(check.states[:, -1, 0]))
        weights = result.weights
    return {"err": np.array(errs), "oracle": np.array(oracle_dev),
            "policy": np.array(policy_dev), "time": float(np.median(times)),
            "finals": np.array(finals),
            "weights": weights}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=6)
    ap.add_argument("--out", default="benchmarks/results/new_plant_mf.md")
    args = ap.parse_args()
    plant = pendulum()
    demos = expert_demonstrations(plant, BASIS, W_TRUE, STARTS, DT, N)
    ve = feature_expectations(demos, BASIS)
    t0 = time.perf_counter()
    mb = mwal(ModelBasedOracle(plant, BASIS, STARTS, DT, N), ve, **MWAL)
    mb_time = time.perf_counter() - t0

    finals = np.round(np.rad2deg(demos.x[:, -1, 0]), 1).tolist()

    def signed(a):
        return "(" + ", ".join(f"{v:+.3f}" for v in a.mean(0)) + ")"

    lines = ["# A new plant: the README's pendulum, model-based against model-free MWAL", "",
             f"True weights {tuple(W_TRUE.tolist())}, `eps` 0.15, `Z` 0.01, N = {N}, "
             f"dt = {DT}, starts -20..20 deg at rest; expert values "
             f"{np.round(ve, 4).tolist()} (final angles {finals} deg, target 60). "
             f"Model-free: M = {M} uniform transitions, {args.draws} draws (seeds "
             f"0..{args.draws - 1}), ridge 1e-2. Deviations are range-normalised (ranges "
             f"{BASIS.scales.tolist()}), signed means over the draws (accuracy, velocity, "
             f"effort), at the true weights. Times: medians, this run.", "",
             "| learner | weight error | last draw's weights | oracle - expert | its policy "
             "rolled out - expert | its final angles [deg] | MWAL run [s] |",
             "|---|---|---|---|---|---|---|",
             f"| model-based, true pendulum | {np.linalg.norm(mb.weights - W_TRUE):.2e} | "
             f"{np.round(mb.weights, 3).tolist()} | - | - | - | {mb_time:.2f} |"]
    for label, box, points, u_points in ROWS:
        r = model_free_row(plant, ve, box, points, u_points, args.draws)
        lines.append(f"| model-free, {label} | {r['err'].mean():.3f} ± {r['err'].std():.3f} | "
                     f"{np.round(r['weights'], 3).tolist()} | {signed(r['oracle'])} | "
                     f"{signed(r['policy'])} | {r['finals'].min():.1f} to "
                     f"{r['finals'].max():.1f} | {r['time']:.2f} |")
        print(lines[-1], flush=True)
    text = "\n".join(lines) + "\n"
    with open(args.out, "w") as f:
        f.write(text)
    print(text)


if __name__ == "__main__":
    main()
