"""Issue 6: the structure of the wrist's model-free oracle, measured on the study's MF trials.

Every row runs MF-MWAL on trials ``0..TRIALS-1`` of ``mfal study wrist`` (seed 0: the
same auxiliary data per trial in every row) and reports the weight error, the mean
weights and, at ``w*``, three range-normalised errors of the oracle's greedy policy:
the oracle's value against the expert's ``ve`` (the value error of the issue), the
policy's true features (rolled out on the true wrist) against ``ve``, and LSTDf
against those rollouts.

- **A. A separate state grid for the terms of ``Q`` that depend on ``u``**
  (:class:`mfal.product_basis.QuadraticInControls`' ``control_state_basis``; study option
  ``u_points``).  The value part keeps the 6 x 6 grid, the quadratic in ``u`` that the
  greedy step minimises gets a coarser one (grid points per ``(q, qdot)``), so fewer of
  the 600 samples' degrees of freedom go into the coefficients that decide the action.
  Rows B-D use the 6 x 6 grid with ridge 2e-2 (the study's basis before ``u_points``).
- **B. Increments**: fit ``Q_t(x, u) - c V_{t+1}(x)`` instead of ``Q_t`` (``c = 1``:
  advantage-like increments, after Baird's advantage updating; ``V_{t+1}`` at the
  recorded states is known from the previous backup), so that the ridge shrinks
  towards "no change of value" and the small ``u``-dependence is not fitted beside the
  whole value.  A subclass of :class:`mfal.lspi.LSPIf` here, not in :mod:`mfal`.
- **C. The effort scale ``Z`` of the task** (a task-scaling lever, with the study's
  basis before 2026-12-14, ``OLD``).
- **D. The demonstrations' own transitions added to the auxiliary data.**  That uses
  more than the oracle may (its contract: transitions, ``CostBasis``, start states);
  a diagnostic of where data helps.
- **E. Other true weights** (the study's ``--true-weights``): the old basis, the 4 x 3
  ``u`` grid and the 4 x 2 one, which does better at the default ``w*`` only.
- **F. The design of the auxiliary data** (the study's ``auxiliary.design``): independent
  uniform draws (rows A-E) against low-discrepancy designs from :mod:`scipy.stats.qmc`
  over the same box: scrambled Halton (the study's default now), scrambled Sobol and
  Latin hypercube (the last two built here, not study options), with the grids and
  ridges of part A, a separate ridge for LSTDf (``evaluation_ridge``), and at the true
  weights of part E.
- **G. The greedy policy valued on a richer basis**: the study's oracle chooses the
  actions, LSTDf on another basis (same data) values them, for MWAL and at ``w*``; a
  wrapper here, not in :mod:`mfal`.  Does a more accurate evaluation of the same policy
  lower the weight error?
- **H. The box of the auxiliary data** (the study's ``auxiliary.state_box``, Halton,
  the study's basis): how much the sampling region moves the weight error, each edge of
  the default box ``[-1.6, 1.0] x [-10, 35]`` moved alone, and at the true weights of
  part E for the box that does best at the default ``w*``.

Run from the repository root: ``python benchmarks/wrist_mf_structure.py [trials] [long]``
(``long``: trials of the headline rows, the three bases and part H's best box, default 50,
with the study's seed 0 and with seed 1, whose trials no row was chosen on).  Writes
``benchmarks/results/wrist_mf_structure.md``.
"""

from __future__ import annotations

import json
import sys
import time
from multiprocessing import Pool
from pathlib import Path

import numpy as np
from scipy.stats import qmc

ROOT = Path(__file__).resolve().parent
sys.path[:0] = [str(ROOT.parent), str(ROOT)]

import wrist_case as wc  # noqa: E402
from timing import Report  # noqa: E402

from mfal.demonstrations import Transitions  # noqa: E402
from mfal.lspi import GreedyPolicy, GreedyStep, LSPIf, _ValueBounds  # noqa: E402
from mfal.mwal import mwal  # noqa: E402
from models import wrist  # noqa: E402
from studies import wrist as study  # noqa: E402
from studies.auxiliary import auxiliary_transitions, step_transitions  # noqa: E402
from studies.mf_setup import model_free_oracle  # noqa: E402
from studies.runner import trial_seed  # noqa: E402

TRIALS = int(sys.argv[1]) if len(sys.argv) > 1 else 20
LONG = int(sys.argv[2]) if len(sys.argv) > 2 else 50
GRID = {"basis": "quadratic_grid", "points": 6, "width": 1.0}
OLD = {**GRID, "u_points": None, "ridge": 2e-2}      # the study's basis before u_points
NEW = {**GRID, "u_points": [4, 3], "ridge": 1e-2}  # (q, qdot) points


class IncrementLSPIf(LSPIf):
    """LSPIf/LSTDf fitting ``Q_t(x, u) - c V_{t+1}(x)`` (part B); ``c = 0`` is LSPIf."""

    c = 1.0

    def _at(self, states):
        return GreedyStep(self.basis, states, self.lower, self.upper, **self.greedy_options)

    def _clip(self, limits):
        """The bootstrapped values' clip to ``limits`` (as LSPIf's ``clip_values``)."""
        return (lambda v: np.clip(v, *limits)) if self.clip_values else (lambda v: v)

    def optimise(self, running_cost, terminal_cost):
        j, h = np.ravel(running_cost), np.ravel(terminal_cost)
        M, N, c = self.Phi.shape[0], self.horizon, self.c
        here = self._here = getattr(self, "_here", None) or self._at(self.x)
        th = np.empty((N, self.basis.size))
        acts, hacts = np.empty((N - 1, M, 2)), np.empty((N, M, 2))
        sacts = np.empty((N, len(self.start_states), 2))
        V = [np.zeros(M), np.zeros(M), np.zeros(len(self.start_states))]  # x_next, x, starts
        bounds = _ValueBounds(j, h)
        th[N - 1] = self.solve(j + h)
        for t in range(N - 1, -1, -1):
            if t < N - 1:
                clip = self._clip(bounds(N - t - 1))
                th[t] = self.solve(j + clip(V[0]) - c * clip(V[1]))
            steps = [self.greedy_next(th[t], features=False), here(th[t], features=False),
                     self.greedy_start(th[t])]
            if t >= 1:
                acts[t - 1] = steps[0][0]
            hacts[t], sacts[t] = steps[1][0], steps[2][0]
            V = [c * v + s[2] for v, s in zip(V, steps)]
        u0, phi0, _ = self.greedy_start(th[0])
        return GreedyPolicy(th, acts, None, u0, phi0, V[2],
                            {"fit_residual": np.nan, "next_states": self.greedy_next,
                             "start_states": self.start_states, "here": hacts, "starts": sacts})

    def evaluate(self, policy, running_costs, terminal_costs):
        R, Hc = np.asarray(running_costs, float), np.asarray(terminal_costs, float)
        N, c, P = self.horizon, self.c, self.evaluation_projections[0]
        theta = np.empty((N, self.basis.size, R.shape[1]))
        W, bounds = [0.0, 0.0, 0.0], _ValueBounds(R, Hc)
        for t in range(N - 1, -1, -1):
            if t == N - 1:
                theta[t] = P @ (R + Hc)
            else:
                clip = self._clip(bounds(N - t - 1))
                theta[t] = P @ (R + clip(W[0]) - c * clip(W[1]))
            now = [self.greedy_next.values(policy.next_actions[t - 1], theta[t])
                   if t >= 1 else 0.0, self._here.values(policy.info["here"][t], theta[t]),
                   self.basis(self.start_states, policy.info["starts"][t]) @ theta[t]]
            W = [c * w + n for w, n in zip(W, now)]
        return W[2], theta


_BENCH_DESIGNS = {"sobol": lambda d, rng: qmc.Sobol(d, scramble=True, seed=rng),
                  "lhs": lambda d, rng: qmc.LatinHypercube(d, seed=rng)}


def _qmc_transitions(design: str, plant, dt: float, samples: int, rng, state_box) -> Transitions:
    """Part F's designs that the study does not offer, over the study's (x, u) box."""
    lo = np.r_[state_box[0], plant.control_bounds[0]]
    hi = np.r_[state_box[1], plant.control_bounds[1]]
    z = lo + _BENCH_DESIGNS[design](len(lo), rng).random(samples) * (hi - lo)
    return step_transitions(plant, dt, z[:, :plant.nx], z[:, plant.nx:])


class EvaluatedWith:
    """The oracle's greedy policy for ``w``, valued by LSTDf of another LSPIf (part G)."""

    def __init__(self, oracle, lspi: LSPIf):
        self.oracle, self.lspi = oracle, lspi

    def __call__(self, w):
        self.oracle(w)
        p, E = self.oracle.last.policy, self.lspi
        valued = GreedyPolicy(np.full((E.horizon, E.basis.size), np.nan), p.next_actions, None,
                              p.start_actions, E.basis(E.start_states, p.start_actions),
                              np.full(len(p.start_actions), np.nan),
                              {"next_states": E.greedy_next, "start_states": E.start_states})
        costs = (self.oracle.running_costs, self.oracle.terminal_costs)
        return E.evaluate(valued, *costs)[0].mean(axis=0)


def trial(task) -> dict:
    """One MF-MWAL run of row ``spec`` on study trial ``t``, and its greedy policy at ``w*``."""
    spec, t = task
    S = {**study.SETTINGS, **spec.get("settings", {})}
    demos, ve = study.demonstrations(json.dumps(S, sort_keys=True))
    basis, plant, aux = study.basis_from(S), wrist(), S["auxiliary"]
    w_true = np.asarray(S["true_weights"])
    start = time.perf_counter()
    rng = np.random.default_rng(trial_seed(spec.get("seed", 0), t))
    design = spec.get("design", "uniform")
    if design in _BENCH_DESIGNS:
        data = _qmc_transitions(design, plant, S["dt"], aux["samples"], rng, aux["state_box"])
    else:
        data = auxiliary_transitions(plant, S["dt"], aux["samples"], rng,
                                     state_box=aux["state_box"], design=design)
    if spec.get("demonstrations"):
        n = spec["demonstrations"]
        data = Transitions(np.vstack([data.x, demos.x[:, :n].reshape(-1, 2)]),
                           np.vstack([data.u, demos.u[:, :n].reshape(-1, 2)]),
                           np.vstack([data.x_next, demos.x[:, 1:n + 1].reshape(-1, 2)]), data.dt)
    oracle = model_free_oracle(data, basis, demos.start_states, S["horizon"],
                               spec.get("model_free", OLD), rng,
                               control_box=plant.control_bounds)
    if "increment" in spec:
        oracle.lspi.__class__ = IncrementLSPIf
        oracle.lspi.c = spec["increment"]
    valued = oracle
    if "evaluate_with" in spec:
        valued = EvaluatedWith(oracle, model_free_oracle(
            data, basis, demos.start_states, S["horizon"], spec["evaluate_with"],
            np.random.default_rng(0), control_box=plant.control_bounds).lspi)
    res = mwal(valued, ve, ranges=basis.scales, true_weights=w_true, **S["mwal"])
    run = time.perf_counter() - start
    v = valued(w_true)
    true = wc.rollout_values(oracle, S["dt"], basis, demos.start_states)
    r = basis.scales
    return {"error": float(np.linalg.norm(res.weights - w_true)), "weights": res.weights,
            "oracle": (v - ve) / r, "policy": (true - ve) / r, "lstd": (v - true) / r,
            "time": run}


ROWS = [
    ("A", "6 x 6 grid, ridge 2e-2 (the study before u_points)", {"model_free": OLD}),
    ("A", "6 x 6, ridge 1e-2", {"model_free": {**OLD, "ridge": 1e-2}}),
    ("A", "u part 5 x 5, ridge 1e-2", {"model_free": {**NEW, "u_points": 5}}),
    ("A", "u part 4 x 4, ridge 1e-2", {"model_free": {**NEW, "u_points": 4}}),
    ("A", "u part 4 x 3, ridge 2e-2", {"model_free": {**NEW, "ridge": 2e-2}}),
    ("A", "u part 4 x 3, ridge 1e-2 (study default before the Halton design)",
     {"model_free": NEW}),
    ("A", "u part 4 x 3, ridge 5e-3", {"model_free": {**NEW, "ridge": 5e-3}}),
    ("A", "u part 4 x 2, ridge 1e-2", {"model_free": {**NEW, "u_points": [4, 2]}}),
    ("A", "u part 3 x 4, ridge 1e-2", {"model_free": {**NEW, "u_points": [3, 4]}}),
    ("A", "u part 3 x 2, ridge 1e-2", {"model_free": {**NEW, "u_points": [3, 2]}}),
    ("A", "u part 5 x 3, ridge 1e-2", {"model_free": {**NEW, "u_points": [5, 3]}}),
    ("A", "u part 2 x 2, ridge 1e-2", {"model_free": {**NEW, "u_points": 2}}),
    ("A", "value part 9 x 9, u part 6 x 6, ridge 2e-2",
     {"model_free": {**OLD, "points": 9, "u_points": 6}}),
    ("B", "increments, c = 0.5", {"increment": 0.5}),
    ("B", "increments, c = 1", {"increment": 1.0}),
    ("C", "Z = 0.005", {"settings": {"Z": 0.005}}),
    ("C", "Z = 0.02", {"settings": {"Z": 0.02}}),
    ("D", "+ demonstrations' first 10 steps (50 transitions)", {"demonstrations": 10}),
    ("D", "+ whole demonstrations (125 transitions)", {"demonstrations": 25}),
] + [("E", f"w* = {w}, {name}", {"settings": {"true_weights": w}, "model_free": mf})
     for w in ([0.45, 0.03, 0.52], [0.6, 0.03, 0.37])
     for name, mf in (("6 x 6, ridge 2e-2", OLD), ("u part 4 x 3", NEW),
                      ("u part 4 x 2", {**NEW, "u_points": [4, 2]}))]
HALTON = {"design": "halton", "model_free": NEW}  # the study's default
ROWS += [
    ("F", "Halton, u part 4 x 3, ridge 1e-2 (study default)", HALTON),
    ("F", "Sobol (600 points: not a power of 2), u part 4 x 3", {**HALTON, "design": "sobol"}),
    ("F", "Latin hypercube, u part 4 x 3", {**HALTON, "design": "lhs"}),
    ("F", "Halton, 6 x 6 grid, ridge 2e-2", {**HALTON, "model_free": OLD}),
    ("F", "Halton, u part 4 x 2", {**HALTON, "model_free": {**NEW, "u_points": [4, 2]}}),
    ("F", "Halton, u part 5 x 3", {**HALTON, "model_free": {**NEW, "u_points": [5, 3]}}),
    ("F", "Halton, u part 4 x 4", {**HALTON, "model_free": {**NEW, "u_points": 4}}),
    ("F", "Halton, u part 4 x 3, ridge 2e-2", {**HALTON, "model_free": {**NEW, "ridge": 2e-2}}),
    ("F", "Halton, u part 4 x 3, ridge 5e-3", {**HALTON, "model_free": {**NEW, "ridge": 5e-3}}),
    ("F", "Halton, value part 7 x 7, u part 4 x 3",
     {**HALTON, "model_free": {**NEW, "points": 7}}),
    ("F", "Halton, u part 4 x 3 with kernel width 1.2",
     {**HALTON, "model_free": {**NEW, "u_width": 1.2}}),
] + [("F", f"Halton, u part 4 x 3, LSTDf ridge {r:g} (evaluation_ridge)",
      {**HALTON, "model_free": {**NEW, "evaluation_ridge": r}}) for r in (2e-2, 5e-2, 1e-1)
     ] + [("F", f"w* = {w}, Halton, {name}", {**HALTON, "settings": {"true_weights": w},
                                              "model_free": mf})
          for w in ([0.45, 0.03, 0.52], [0.6, 0.03, 0.37])
          for name, mf in (("u part 4 x 3 (default)", NEW),
                           ("u part 4 x 2", {**NEW, "u_points": [4, 2]}),
                           ("LSTDf ridge 5e-2", {**NEW, "evaluation_ridge": 5e-2}))]
ROWS += [("G", f"w* = {w}, Halton, 4 x 3 policy, LSTDf on {name}",
          {**HALTON, "settings": {"true_weights": w}, "evaluate_with": ev})
         for w in ([0.5, 0.03, 0.47], [0.6, 0.03, 0.37])
         for name, ev in (("the 6 x 6 grid, ridge 2e-2", OLD),
                          ("a 6 x 4 u part, ridge 2e-2",
                           {**NEW, "u_points": [6, 4], "ridge": 2e-2}))]


def _box(**edges) -> dict:
    """The study's auxiliary settings with edges (``q_lo``, ``v_lo``, ``q_hi``, ``v_hi``) of
    its state box moved."""
    (q_lo, v_lo), (q_hi, v_hi) = study.SETTINGS["auxiliary"]["state_box"]
    e = {"q_lo": q_lo, "v_lo": v_lo, "q_hi": q_hi, "v_hi": v_hi, **edges}
    box = [[e["q_lo"], e["v_lo"]], [e["q_hi"], e["v_hi"]]]
    return {"auxiliary": {"samples": study.SETTINGS["auxiliary"]["samples"], "state_box": box}}


def _box_label(settings: dict) -> str:
    (q_lo, v_lo), (q_hi, v_hi) = settings["auxiliary"]["state_box"]
    return f"box q in [{q_lo}, {q_hi}], qdot in [{v_lo}, {v_hi}]"


ROWS += [("H", _box_label(_box(**b)), {**HALTON, "settings": _box(**b)})
         for b in ({"q_lo": -1.7}, {"q_lo": -1.5}, {"q_hi": 0.8}, {"q_hi": 1.2},
                   {"v_lo": -8.0}, {"v_lo": -12.0}, {"v_hi": 28.0}, {"v_hi": 30.0},
                   {"v_hi": 32.0}, {"v_hi": 38.0})]
ROWS += [("H", f"w* = {w}, box qdot in [-10, 32]",
          {**HALTON, "settings": {**_box(v_hi=32.0), "true_weights": w}})
         for w in ([0.45, 0.03, 0.52], [0.6, 0.03, 0.37])]
HEADLINE = [next(r for r in ROWS if r[2] == spec)
            for spec in ({"model_free": OLD}, {"model_free": NEW}, HALTON,
                         {**HALTON, "settings": _box(v_hi=32.0)})]


def _row(label: str, results: list) -> str:
    e = np.array([r["error"] for r in results])
    w = np.mean([r["weights"] for r in results], axis=0)
    cells = [f"{e.mean():.3f} ± {e.std():.3f}", f"{np.median(e):.3f}",
             "(" + ", ".join(f"{x:.3f}" for x in w) + ")"]
    for key in ("oracle", "policy", "lstd"):
        a = np.array([r[key] for r in results])
        cells.append(f"{np.mean(np.abs(a)):.3f} ({', '.join(f'{x:+.3f}' for x in a.mean(0))})")
    cells.append(f"{np.median([r['time'] for r in results]):.2f}")
    return f"| {label} | " + " | ".join(cells) + " |"


def main() -> None:
    head = ("| row | weight error | median | mean weights | oracle vs ve at w* (signed) | "
            "policy vs ve | LSTDf vs rollout | run [s] |")
    rule = "|---|---|---|---|---|---|---|---|"
    out = Report(ROOT / "results" / "wrist_mf_structure.md")
    intro = ["# Wrist: the structure of the model-free oracle (issue 6)", "",
             f"Trials 0..{TRIALS - 1} of `mfal study wrist` (seed 0) per row; the study's "
             f"task scaling (eps 0.15, Z 0.01, w* = (0.5, 0.03, 0.47)) and M = 600 "
             f"independent uniform draws unless the row says otherwise.  Errors at w* are "
             f"range-normalised, mean of |.| over the features with the signed mean per "
             f"feature (accuracy, velocity, effort) in brackets; the issue's targets are "
             f"0.05 for the weight error and for the oracle's value error.  Run = the data, "
             f"the oracle's set-up and MWAL, the median of the run that wrote the row (rows "
             f"written by different runs do not compare).", ""]
    for line in intro:
        out(line)
    with Pool(2) as pool:
        part = None
        for name, label, spec in ROWS:
            if name != part:
                for line in ("", f"## {name}", "", head, rule):
                    out(line)
                part = name
            res = pool.map(trial, [(spec, t) for t in range(TRIALS)])
            out(_row(label, res))
        for seed in (0, 1):  # seed 1: trials the rows above did not choose from
            for line in ("", f"## The headline rows on {LONG} trials, seed {seed}", "", head,
                         rule):
                out(line)
            for _, label, spec in HEADLINE:
                tasks = [({**spec, "seed": seed}, t) for t in range(LONG)]
                out(_row(label, pool.map(trial, tasks)))
    out.save()


if __name__ == "__main__":
    main()
