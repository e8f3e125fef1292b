"""Issue 6: is the wrist's MF-MWAL weight error bias or scatter, and what moves each?

Every row runs MF-MWAL on trials ``0..TRIALS-1`` of ``mfal study wrist`` (the study's
settings and seed unless the row says otherwise; the same auxiliary data per trial in
rows of one seed and M) at each of the three true weights of the wrist study's table,
and reports the weight error, the mean weights, the s.d. over trials of the learnt
``w1`` (the scatter; ``w3`` mirrors it) and the oracle's value error at ``w*``.

- **A. M**: 600 (the issue's), 1200 and 2400 Halton transitions with the study's basis.
- **C. A control design denser at the box's edges**: the Halton points' control
  coordinates warped by ``(1 - cos(pi h)) / 2`` (arcsine marginals) or by the Beta(0.7,
  0.7) quantile, the states as before; built here, not a study option.  Quadratic
  regression in ``u`` is best determined by points at the edges and the middle.
- **D. A temporal ridge**: ``theta_t = argmin |Phi theta - y_t|^2 + l0 |theta|_D^2 +
  l1 |theta - theta_{t+1}|_D^2`` (``D`` the relative ridge's diagonal) in LSPIf and
  LSTDf, which shrinks each backup's fit towards the next step's instead of towards zero
  alone; a subclass of :class:`mfal.lspi.LSPIf` here, not in :mod:`mfal`.  With seed 1
  as well, whose trials no setting was chosen on.
- **B. Does the scatter belong to the draw or to the basis?** (written last)  Per trial,
  MWAL on six bases of the same draw; the correlation over trials of their ``w1``
  deviations, and the error of the weights averaged over the bases.  Then a local linear
  model of ``v(w)``, fitted on 30 random weights within 0.1 of MWAL's result and on MWAL's
  own iterates there, and the weights where that model's range-normalised gaps to ``ve`` are equal
  (MWAL's fixed point without the jumps of ``v(w)`` where the greedy action switches).

Run from the repository root: ``python benchmarks/wrist_mf_variance.py [trials]`` (default
50).  Writes ``benchmarks/results/wrist_mf_variance.md``.
"""

from __future__ import annotations

import json
import sys
import time
from multiprocessing import Pool
from pathlib import Path

import numpy as np
import scipy.linalg
from scipy.optimize import minimize
from scipy.stats import beta, qmc

ROOT = Path(__file__).resolve().parent
sys.path[:0] = [str(ROOT.parent), str(ROOT)]

from timing import Report  # noqa: E402

from mfal.lspi import LSPIf  # noqa: E402
from mfal.mwal import mwal  # noqa: E402
from models import wrist  # noqa: E402
from studies import wrist as study  # noqa: E402
from studies.auxiliary import auxiliary_transitions, step_transitions  # noqa: E402
from studies.mf_setup import model_free_oracle  # noqa: E402
from studies.runner import trial_seed  # noqa: E402

TRIALS = int(sys.argv[1]) if len(sys.argv) > 1 else 50
WEIGHTS = ([0.5, 0.03, 0.47], [0.45, 0.03, 0.52], [0.6, 0.03, 0.37])
WARPS = {"arcsine": lambda h: 0.5 * (1.0 - np.cos(np.pi * h)),
         "beta 0.7": lambda h: beta.ppf(h, 0.7, 0.7)}


class TemporalLSPIf(LSPIf):
    """LSPIf/LSTDf whose backups also shrink towards the next step's fit (part D).

    The oracle's ``ridge`` is ``l0 + l1``; ``l1`` is :attr:`temporal`.  Both backward
    recursions call :meth:`solve` once per fold and step, from ``t = N - 1`` down, so the
    previous call's solution is ``theta_{t+1}``.
    """

    temporal = 0.0

    def _shrink(self, fold: int) -> np.ndarray:
        """``(A + (l0 + l1) D)^-1 l1 D`` of ``fold`` (LSTDf's factors are the policy's here)."""
        if not hasattr(self, "_K"):
            self._K = []
            for rows, factor in zip(self.fold_rows, self._value_factors):
                Pf = self.Phi[rows]
                d = np.full(self.basis.size, self.temporal * np.trace(Pf.T @ Pf) / self.basis.size)
                d[list(getattr(self.basis, "unpenalised", ()))] = 0.0
                self._K.append(scipy.linalg.cho_solve(factor, np.diag(d)))
        return self._K[fold]

    def solve(self, targets, fold: int = 0, projections=None):
        theta = super().solve(targets, fold, projections)
        key = (fold, projections is None)
        if key in self._previous:
            theta = theta + self._shrink(fold) @ self._previous[key]
        self._previous[key] = theta
        return theta

    def optimise(self, running_cost, terminal_cost):
        self._previous = {}
        return super().optimise(running_cost, terminal_cost)

    def evaluate(self, policy, running_costs, terminal_costs):
        self._previous = {}
        return super().evaluate(policy, running_costs, terminal_costs)


def _transitions(S: dict, warp: str | None, rng):
    """The study's Halton transitions; with ``warp``, its control coordinates warped."""
    aux, plant = S["auxiliary"], wrist()
    if warp is None:
        return auxiliary_transitions(plant, S["dt"], aux["samples"], rng,
                                     state_box=aux["state_box"], design=aux["design"])
    # as auxiliary_transitions' Halton design (same draws), then the warp
    lo = np.r_[aux["state_box"][0], plant.control_bounds[0]]
    hi = np.r_[aux["state_box"][1], plant.control_bounds[1]]
    z = qmc.Halton(len(lo), scramble=True, seed=rng).random(aux["samples"])
    z[:, plant.nx:] = WARPS[warp](z[:, plant.nx:])
    z = lo + z * (hi - lo)
    return step_transitions(plant, S["dt"], z[:, :plant.nx], z[:, plant.nx:])


def _oracle(S: dict, spec: dict, t: int):
    demos, ve = study.demonstrations(json.dumps(S, sort_keys=True))
    rng = np.random.default_rng(trial_seed(spec.get("seed", 0), t))
    data = _transitions(S, spec.get("warp"), rng)
    basis = study.basis_from(S)
    oracle = model_free_oracle(data, basis, demos.start_states, S["horizon"],
                               {**S["model_free"], **spec.get("model_free", {})}, rng,
                               control_box=wrist().control_bounds)
    if spec.get("temporal"):
        oracle.lspi.__class__ = TemporalLSPIf
        oracle.lspi.temporal = spec["temporal"]
    return oracle, ve, basis


def _settings(spec: dict, w) -> dict:
    S = json.loads(json.dumps(study.SETTINGS))
    S["true_weights"] = list(w)
    S["auxiliary"]["samples"] = spec.get("samples", S["auxiliary"]["samples"])
    return S


def trial(task) -> dict:
    """One MF-MWAL run of ``spec`` at true weights ``w`` on study trial ``t``."""
    spec, w, t = task
    S = _settings(spec, w)
    start = time.perf_counter()
    oracle, ve, basis = _oracle(S, spec, t)
    res = mwal(oracle, ve, ranges=basis.scales, **S["mwal"])
    run = time.perf_counter() - start
    w = np.asarray(w)
    value = np.mean(np.abs(oracle(w) - ve) / basis.scales)
    return {"error": float(np.linalg.norm(res.weights - w)), "weights": res.weights,
            "value": float(value), "time": run}


def smoothed(task) -> dict:
    """MWAL's result and the fixed point of a local linear model of ``v(w)`` (part B)."""
    spec, w, t = task
    S = _settings(spec, w)
    oracle, ve, basis = _oracle(S, spec, t)
    res = mwal(oracle, ve, ranges=basis.scales, **S["mwal"])
    w0, R, g = np.asarray(res.weights), np.asarray(basis.scales), np.random.default_rng(1000 + t)
    near = [(a, v) for a, v in zip(res.history["weights"], res.history["values"])
            if np.linalg.norm(a - w0) < 0.1]
    while len(near) < 30 + sum(np.linalg.norm(a - w0) < 0.1 for a in res.history["weights"]):
        d = g.normal(size=3)
        d = (d - d.mean()) * 0.1 * np.sqrt(g.uniform()) / np.linalg.norm(d - d.mean())
        if np.min(w0 + d) > 1e-4:
            near.append((w0 + d, oracle(w0 + d)))
    W, V = np.array([a for a, _ in near]), np.array([v for _, v in near]) / R
    coef = np.linalg.lstsq(np.c_[np.ones(len(W)), W[:, :2] - w0[:2]], V, rcond=None)[0]

    def unequal(y):  # spread of the model's normalised gaps: zero at MWAL's fixed point
        gap = coef[0] + (y - w0[:2]) @ coef[1:] - ve / R
        return np.sum((gap - gap.mean()) ** 2)

    y = minimize(unequal, w0[:2], bounds=[(0, 1)] * 2, method="SLSQP",
                 constraints=[{"type": "ineq", "fun": lambda y: 1 - y.sum()}]).x
    w = np.asarray(w)
    return {"mwal": float(np.linalg.norm(w0 - w)), "smooth": float(np.linalg.norm(
        np.r_[y, 1 - y.sum()] - w)), "w1": (w0[0], y[0])}


def _row(label: str, w, results: list) -> str:
    e = np.array([r["error"] for r in results])
    W = np.array([r["weights"] for r in results])
    return (f"| {label} | ({', '.join(f'{x:g}' for x in w)}) | {e.mean():.3f} ± {e.std():.3f} | "
            f"{np.median(e):.3f} | ({', '.join(f'{x:.3f}' for x in W.mean(0))}) | "
            f"{W[:, 0].std():.3f} | {np.mean([r['value'] for r in results]):.3f} | "
            f"{np.median([r['time'] for r in results]):.2f} |")


ROWS = [("A", "M = 600 (study default)", {}), ("A", "M = 1200", {"samples": 1200}),
        ("A", "M = 2400", {"samples": 2400})]
ROWS += [("C", f"controls warped, {k}", {"warp": k}) for k in WARPS]
ROWS += [("C", "controls warped, arcsine, M = 2400", {"warp": "arcsine", "samples": 2400})]
ROWS += [("D", f"temporal ridge l1 = {l1:g}, l0 = {l0:g}{s}",
          {"temporal": l1, "model_free": {"ridge": l0 + l1}, "seed": seed})
         for seed, s in ((0, ""), (1, ", seed 1"))
         for l1, l0 in ((5e-3, 1e-2), (1e-2, 1e-2))]
ROWS += [("D", "study default, seed 1", {"seed": 1})]
BASES = [("study's", {}), ("value grid 5 x 5", {"points": 5}), ("value grid 7 x 7", {"points": 7}),
         ("u grid 3 x 3", {"u_points": [3, 3]}), ("u grid 4 x 2", {"u_points": [4, 2]}),
         ("u grid 5 x 3", {"u_points": [5, 3]})]
PARTS = {"A": "A. The number of transitions M", "C": "C. Controls denser at the box's edges",
         "D": "D. A temporal ridge"}
HEAD = ("| row | w* | weight error | median | mean weights | s.d. of w1 | value error at w* | "
        "run [s] |")


def _study() -> str:
    """The study's auxiliary data and basis, as the header states them."""
    S, aux = study.SETTINGS, study.SETTINGS["auxiliary"]
    mf, grid = S["model_free"], " x ".join(map(str, S["model_free"]["u_points"]))
    return (f"M = {aux['samples']} {aux['design'].title()} transitions, {mf['points']} x "
            f"{mf['points']} value grid, {grid} u grid, ridge {mf['ridge']:g}, eps {S['eps']:g}")


def main() -> None:
    out = Report(ROOT / "results" / "wrist_mf_variance.md")
    for line in ["# Wrist: bias and scatter of the MF-MWAL weights (issue 6)", "",
                 f"Trials 0..{TRIALS - 1} of `mfal study wrist` per row (seed 0 unless the row "
                 f"says otherwise), the study's settings ({_study()}) unless the row says "
                 f"otherwise.  Weight error: Euclidean, mean ± s.d. over trials; value error: "
                 f"the oracle's v(w*) against ve, range-normalised, mean over features (target "
                 f"0.05).  Run = the data, the oracle's set-up and MWAL, median.", ""]:
        out(line)
    done = {}  # (spec, w) -> trials: part B's study basis is part A's first row
    with Pool(2) as pool:
        part = None
        for name, label, spec in ROWS:
            if name != part:
                for line in ("", f"## {PARTS[name]}", "", HEAD, "|---" * 8 + "|"):
                    out(line)
                part = name
            for w in WEIGHTS:
                res = done[json.dumps([spec, w])] = pool.map(
                    trial, [(spec, w, t) for t in range(TRIALS)])
                out(_row(label, w, res))
        for line in ("", "## B. Scatter: shared by the bases of one draw?", "",
                     "| basis (default w*) | weight error | mean weights | s.d. of w1 |",
                     "|---|---|---|---|"):
            out(line)
        w = WEIGHTS[0]
        runs = [pool.map(trial, [({"model_free": mf}, w, t) for t in range(TRIALS)]) if mf
                else done[json.dumps([{}, w])] for _, mf in BASES]
        dev = np.array([[r["weights"][0] - w[0] for r in rs] for rs in runs])
        for (label, _), rs in zip(BASES, runs):
            W = np.array([r["weights"] for r in rs])
            e = np.linalg.norm(W - w, axis=1)
            out(f"| {label} | {e.mean():.3f} ± {e.std():.3f} | "
                f"({', '.join(f'{x:.3f}' for x in W.mean(0))}) | {W[:, 0].std():.3f} |")
        avg = np.mean([[r["weights"] for r in rs] for rs in runs], axis=0)
        e = np.linalg.norm(avg - w, axis=1)
        out(f"| weights averaged over the six | {e.mean():.3f} ± {e.std():.3f} | "
            f"({', '.join(f'{x:.3f}' for x in avg.mean(0))}) | {avg[:, 0].std():.3f} |")
        C = np.corrcoef(dev)[np.triu_indices(len(BASES), 1)]
        out("")
        out(f"Correlation over trials of the bases' w1 deviations ({C.size} pairs): median "
            f"{np.median(C):.2f}, range {C.min():.2f} to {C.max():.2f}.")
        sm = pool.map(smoothed, [({}, w, t) for t in range(TRIALS)])
        a, b = np.array([r["mwal"] for r in sm]), np.array([r["smooth"] for r in sm])
        w1 = np.array([r["w1"] for r in sm])
        out("")
        out(f"Local linear model of v(w) (default w*): weight error {b.mean():.3f} ± {b.std():.3f} "
            f"against MWAL's {a.mean():.3f} ± {a.std():.3f} on the same trials; their w1 "
            f"correlate {np.corrcoef(w1.T)[0, 1]:.2f} over trials.")
    out.save()


if __name__ == "__main__":
    main()
