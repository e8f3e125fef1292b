"""Diagnose model-free MWAL with a graph-Laplacian basis on the LQR case (Table I).

For each configuration of the auxiliary data (mass, sampling box, keeping ``x_next``
in the box) and of the basis (eigenvectors, k, kernel width, ridge, the box that
scales the graph, reference nodes uniform or drawn from the data), measured against
the Riccati truth :func:`studies.lqr.riccati_values`, averaged over seeds:

- ``e_greedy``: relative error of the oracle's ``v(w*)`` (LSPIf greedy policy + LSTDf),
- ``e_fixed``: relative error of LSTDf of the *Riccati* policy (evaluation alone),
- ``du0``: mean |greedy u_0 - Riccati u_0| at the start states, relative to max |u_0|,
- ``fit``: RMS residual of the last-step fit ``Q_1 ~ phi theta`` over the range of its target.

Then MF-MWAL weight errors for a few configurations and the dependence on ``M``.
A prototype basis (state-space graph Laplacian times ``(1, s, s^2)`` in the scaled
control ``s``, quadratic in ``u`` so the greedy step is closed-form) is measured as a
candidate change to ``mfal/bases.py``.

Run from the repo root: ``python benchmarks/lqr_laplacian_sweep.py [--quick]``.
Writes ``benchmarks/results/lqr_laplacian.md``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from mfal.bases import GraphLaplacian, QuadraticInU, ValueBasis
from mfal.demonstrations import Transitions
from mfal.model_free import ModelFreeOracle
from mfal.mwal import mwal
from models import point_mass
from ocp import quadratic_basis
from studies.lqr import SETTINGS, _linear_model, riccati_values

W_STAR = np.array([0.8, 0.2])
STARTS = np.array(SETTINGS["starts"], float)
# max |u| and max |qdot| on the optimal paths at w* (from the Riccati solution)
PATH_EXTENT = {0.01: (10.4, 20.7), 0.02: (5.8, 5.8), 0.05: (2.5, 1.0)}
BASE = dict(mass=0.01, f=None, sbox=[[-3.5, -30.0], [3.5, 30.0]], ubox=[[-15.0], [15.0]],
            reject=False, ref="uniform", zscale=1.0, n_eig=60, k=30, width=0.6, constant=True,
            ridge=None, candidates=41, refine=1, product=False, ranges=[3.0, 2.0])


def config(**kw) -> dict:
    """A configuration; ``f`` sets the boxes to ``f`` times the w* path extent."""
    c = {**BASE, **kw}
    if c["f"] is not None:
        U, V = PATH_EXTENT[c["mass"]]
        c["sbox"] = [[-3.5, -c["f"] * V], [3.5, c["f"] * V]]
        c["ubox"] = [[-c["f"] * U], [c["f"] * U]]
    return c


def transitions(c: dict, M: int, rng: np.random.Generator) -> Transitions:
    """Uniform (x, u) in the boxes; with ``reject`` only those whose x_next stays in the box."""
    step = point_mass(c["mass"]).discretize(SETTINGS["dt"])
    (xlo, xhi), (ulo, uhi) = np.array(c["sbox"], float), np.array(c["ubox"], float)
    parts, n = [], 0
    while n < M:
        x, u = rng.uniform(xlo, xhi, (4 * M, 2)), rng.uniform(ulo, uhi, (4 * M, 1))
        xn = np.asarray(step.map(4 * M)(x.T, u.T)).T
        keep = np.all((xn >= xlo) & (xn <= xhi), axis=1) if c["reject"] else np.ones(4 * M, bool)
        parts.append((x[keep], u[keep], xn[keep]))
        n += int(keep.sum())
    x, u, xn = (np.concatenate([p[i] for p in parts])[:M] for i in range(3))
    return Transitions(x, u, xn, SETTINGS["dt"])


class StateLaplacianQuadraticU(ValueBasis):
    """Prototype: ``phi(x, u) = psi(x) (x) (1, s, s^2)``, ``psi`` a state-space graph Laplacian.

    Quadratic in ``u``, so LSPIf's greedy step is the exact box-QP (no candidate search
    to exploit fitting wiggles in ``u``).  Scalar control only.
    """

    quadratic_in_u = True

    def __init__(self, state_basis: GraphLaplacian, control_box):
        lo, hi = (np.atleast_1d(np.asarray(b, float)) for b in control_box)
        if lo.size != 1:
            raise ValueError("control_box: the prototype supports one control")
        self.psi, self.nx = state_basis, state_basis.n_inputs
        super().__init__(self.nx + 1, (np.r_[state_basis.lower, lo], np.r_[state_basis.upper, hi]))
        self.size = 3 * state_basis.size
        self.a = float(2.0 / (hi - lo)[0])
        self.b = float(-1.0 - self.a * lo[0])

    def _features(self, zs: np.ndarray) -> np.ndarray:
        p, s = self.psi._features(zs[:, :self.nx]), zs[:, self.nx:]
        return np.hstack([p, p * s, p * s**2])

    def u_quadratic_form(self, x) -> QuadraticInU:
        p = self.psi._features(self.psi.scaled(np.asarray(x, float)))
        P, n = p.shape
        a, b = self.a, self.b
        H, g, c = np.zeros((P, 3 * n, 1, 1)), np.zeros((P, 3 * n, 1)), np.zeros((P, 3 * n))
        c[:, :n] = p
        g[:, n:2 * n, 0], c[:, n:2 * n] = a * p, b * p
        H[:, 2 * n:, 0, 0], g[:, 2 * n:, 0], c[:, 2 * n:] = a * a * p, 2 * a * b * p, b * b * p
        return QuadraticInU(H, g, c)


def oracle(c: dict, M: int, seed: int) -> ModelFreeOracle:
    rng = np.random.default_rng(seed)
    data = transitions(c, M, rng)
    (xlo, xhi), (ulo, uhi) = c["sbox"], c["ubox"]
    if c["product"]:
        ref = data.x[rng.choice(M, 125, replace=False)] if c["ref"] == "data" else 125
        psi = GraphLaplacian(c["n_eig"], k=c["k"], kernel_width=c["width"], reference=ref, rng=rng,
                             scale=(xlo, xhi), constant=c["constant"])
        return ModelFreeOracle(data, quadratic_basis(), StateLaplacianQuadraticU(psi, c["ubox"]),
                               STARTS, SETTINGS["horizon"], c["ubox"], ridge=c["ridge"])
    zlo, zhi = np.array([*xlo, *ulo], float), np.array([*xhi, *uhi], float)
    mid, half = (zlo + zhi) / 2, (zhi - zlo) / 2 * c["zscale"]
    ref = (np.hstack([data.x, data.u])[rng.choice(M, 125, replace=False)] if c["ref"] == "data"
           else 125)
    basis = GraphLaplacian(c["n_eig"], k=c["k"], kernel_width=c["width"], reference=ref, rng=rng,
                           scale=(mid - half, mid + half), constant=c["constant"])
    return ModelFreeOracle(data, quadratic_basis(), basis, STARTS, SETTINGS["horizon"], c["ubox"],
                           ridge=c["ridge"], candidates=c["candidates"], refine=c["refine"])


def riccati_gains(w, mass: float):
    A, B = _linear_model(mass, SETTINGS["dt"])
    P, gains = w[0] * np.eye(2), []
    for _ in range(SETTINGS["horizon"]):
        K = np.linalg.solve(w[1] * SETTINGS["dt"] + B.T @ P @ B, B.T @ P @ A)
        P = A.T @ P @ (A - B @ K)
        gains.append(K)
    return gains[::-1]


def diagnose(c: dict, M: int, seeds) -> dict:
    s = {**SETTINGS, "mass": c["mass"]}
    truth, gains = riccati_values(W_STAR, s), riccati_gains(W_STAR, c["mass"])
    rows = []
    for seed in seeds:
        o = oracle(c, M, seed)
        v = o(W_STAR)
        u0 = o.action(0, STARTS).ravel()
        ur = (-STARTS @ gains[0].T).ravel()
        fixed = o.lspi.fixed_policy(lambda t, x: -x @ gains[t].T)
        vf = o.lspi.evaluate(fixed, o.running_costs, o.terminal_costs)[0].mean(axis=0)
        target = (o.running_costs + o.terminal_costs) @ W_STAR
        res = o.lspi.Phi @ o.last.policy.theta[-1] - target
        rows.append([*(v / truth - 1), *(vf / truth - 1),
                     np.mean(np.abs(u0 - ur)) / np.abs(ur).max(),
                     np.sqrt(np.mean(res**2)) / np.ptp(target)])
    r = np.array(rows)
    return {"e_greedy": r[:, 0:2].mean(0), "e_greedy_sd": r[:, 0:2].std(0),
            "e_fixed": r[:, 2:4].mean(0), "du0": r[:, 4].mean(), "fit": r[:, 5].mean()}


def weight_errors(c: dict, M: int, seeds) -> np.ndarray:
    s = {**SETTINGS, "mass": c["mass"]}
    ve = riccati_values(W_STAR, s)
    out = []
    for seed in seeds:
        r = mwal(oracle(c, M, seed), ve, ranges=c["ranges"], max_iterations=300, tol=1e-9,
                 true_weights=W_STAR)
        out.append(np.linalg.norm(r.weights - W_STAR))
    return np.array(out)


def label(c: dict) -> str:
    keys = ("mass", "f", "reject", "zscale", "ref", "n_eig", "k", "width", "ridge", "candidates",
            "product")
    return ", ".join(f"{k}={c[k]}" for k in keys if c[k] != BASE[k])


CONFIGS = [
    config(),                                     # the previous study settings (m = 0.01, wide box)
    config(f=1.15),                                               # tight box, m = 0.01
    config(f=1.15, reject=True),
    config(mass=0.02, f=1.15, reject=True),
    config(mass=0.05, f=1.15, reject=True),
    config(mass=0.02, f=1.15, reject=True, ref="data"),
    config(mass=0.02, f=1.15, reject=True, zscale=3.0, n_eig=20, width=0.4),
    config(mass=0.02, f=1.15, reject=True, n_eig=20, width=0.8, ridge=1e-3),
    config(mass=0.05, f=1.15, reject=True, n_eig=40, width=0.4),
    config(mass=0.05, f=1.15, reject=True, n_eig=10, width=0.4, candidates=7),
    config(mass=0.02, f=1.15, reject=True, n_eig=20, width=0.8, product=True),
    config(mass=0.05, f=1.15, reject=True, n_eig=20, width=0.4, product=True),
]


def density_rows(seeds, mwal_seeds) -> list[str]:
    """Fit, greedy-action and MF-MWAL errors against the graph's density and size."""
    lines = ["## Graph density: k neighbours and eigenvector count (m = 0.02, the study's box)",
             "", "k = 124 = L - 1 connects every pair of nodes: a full Gaussian graph, whose "
             "Nystrom-extended eigenvectors are smooth enough to fit Q's small u-dependence.", "",
             "| configuration | M | Q_1 fit residual | du0 | e_greedy (state, ctrl) "
             "| MF-MWAL weight error per seed | mean |", "|---|---|---|---|---|---|---|"]
    dense = dict(mass=0.02, f=1.15, reject=True, ranges=[3.7, 0.6])
    for kw in (dict(zscale=3.0, n_eig=20, width=0.4), dict(zscale=3.0, n_eig=100, width=0.4),
               dict(zscale=3.0, n_eig=20, width=0.4, k=124),
               dict(zscale=3.0, n_eig=60, width=0.4, k=124),
               dict(zscale=4.0, n_eig=100, width=0.4, k=124),
               dict(zscale=3.0, n_eig=100, width=0.5, k=124)):  # L = 125, the study's before
        c = config(**dense, **kw)
        for M in (300, 900):
            d = diagnose(c, M, seeds)
            e = weight_errors(c, M, mwal_seeds)
            lines.append(f"| {label(c)} | {M} | {d['fit']:.4f} | {d['du0']:.3f} | "
                         f"{np.round(d['e_greedy'], 3).tolist()} | {np.round(e, 3).tolist()} | "
                         f"{e.mean():.3f} |")
            print(lines[-1], flush=True)
    return lines


# the results file's hand-written findings start here; a re-run keeps them after its tables
HAND = "(Below: written by hand"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 seeds, fewer MWAL runs")
    ap.add_argument("--out", default=None, help="default: benchmarks/results/lqr_laplacian.md, "
                    "with --density lqr_laplacian_density.md; with --quick *_quick.md, so "
                    "that a quick run leaves the kept tables")
    ap.add_argument("--density", action="store_true",
                    help="only the graph-density section (k, eigenvectors, M)")
    args = ap.parse_args()
    seeds = range(2 if args.quick else 4)
    start = time.perf_counter()
    tail = "_quick.md" if args.quick else ".md"
    if args.density:
        out = Path(args.out or f"benchmarks/results/lqr_laplacian_density{tail}")
        lines = ["# Graph-Laplacian MF-MWAL on the LQR case: graph density", "",
                 f"`python benchmarks/lqr_laplacian_sweep.py --density"
                 f"{' --quick' if args.quick else ''}`, diagnostics over seeds {list(seeds)} "
                 f"at w* = {W_STAR.tolist()} (see lqr_laplacian.md for the columns), MF-MWAL "
                 f"over seeds {list(range(2 if args.quick else 6))}.  Labels list what differs "
                 f"from the sweep's BASE (n_eig=60, k=30, width=0.6, zscale=1).", ""]
        lines += density_rows(seeds, range(2 if args.quick else 6))
        lines += ["", f"Total time {time.perf_counter() - start:.0f} s.", ""]
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text("\n".join(lines))
        print(f"wrote {out}")
        return
    args.out = args.out or f"benchmarks/results/lqr_laplacian{tail}"
    lines = ["# Graph-Laplacian model-free MWAL on the LQR case: diagnosis", "",
             f"`python benchmarks/lqr_laplacian_sweep.py{' --quick' if args.quick else ''}`, "
             f"seeds {list(seeds)} (the MF-MWAL section: "
             f"{list(range(2 if args.quick else 3))}), M = 300, w* = {W_STAR.tolist()}.  "
             "Relative errors (estimate / Riccati - 1) of the value vector (state, control); "
             "sd over the seeds (population).", "",
             "| configuration | e_greedy (state, ctrl) | sd | e_fixed (LSTDf of Riccati policy) "
             "| du0 | Q_1 fit residual |", "|---|---|---|---|---|---|"]
    print(lines[-2])
    for c in CONFIGS:
        d = diagnose(c, 300, seeds)
        row = (f"| {label(c) or 'previous study settings (m=0.01, wide box)'} | "
               f"{np.round(d['e_greedy'], 3).tolist()} | "
               f"{np.round(d['e_greedy_sd'], 3).tolist()} | {np.round(d['e_fixed'], 3).tolist()} | "
               f"{d['du0']:.2f} | {d['fit']:.3f} |")
        lines.append(row)
        print(row, flush=True)
    lines += ["", "## Dependence on M (bias, not variance)", "",
              "| configuration | M | e_greedy (state, ctrl) |", "|---|---|---|"]
    for c in (CONFIGS[3], CONFIGS[10]):
        for M in (300, 900, 3000):
            d = diagnose(c, M, seeds)
            lines.append(f"| {label(c)} | {M} | {np.round(d['e_greedy'], 3).tolist()} |")
            print(lines[-1], flush=True)
    lines += ["", "## MF-MWAL weight error ||w - w*|| (M = 300)", "",
              "| configuration | MWAL ranges | per seed | mean |", "|---|---|---|---|"]
    for c in (CONFIGS[0], config(mass=0.02, f=1.15, reject=True, zscale=3.0, n_eig=20, width=0.4,
                                  ranges=[3.7, 0.6]),
              config(mass=0.02, f=1.15, reject=True, n_eig=20, width=0.8, product=True,
                     ranges=[3.7, 0.6])):
        e = weight_errors(c, 300, range(2 if args.quick else 3))
        lines.append(f"| {label(c) or 'previous study settings (m=0.01, wide box)'} | "
                     f"{c['ranges']} | "
                     f"{np.round(e, 3).tolist()} | {e.mean():.3f} |")
        print(lines[-1], flush=True)
    lines += ["", f"Total time {time.perf_counter() - start:.0f} s.", ""]
    out = Path(args.out)
    if out.exists() and HAND in out.read_text():  # the findings written by hand stay
        lines += [f"(Tables above: generated by the script on {time.strftime('%Y-%m-%d')}; the "
                  f"findings below may quote an earlier run's tables.)", "",
                  HAND + out.read_text().split(HAND, 1)[1]]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
