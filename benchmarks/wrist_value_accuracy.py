"""Issue 6 diagnostic: the model-free oracle's v(w) on the wrist against ground truth.

For each estimator setting and each of ``DRAWS`` draws of the auxiliary data (and
of the graph's reference samples), build the oracle from M = 600 transitions and
compare, range-normalised (ranges 0.5, 30, 1) and averaged over the 3 features:

- ``err``: the oracle's ``v(w*)`` against ``v*``, the features of the DMS optima on
  the true wrist at the row's own dt and horizon (what MWAL needs; Table I's
  ``||v - v*||``; a dt 0.05 row scored against the dt 0.02 optima would count the
  change of discretisation, 0.05 of range, as oracle error);
- ``mc``: the oracle's greedy policy rolled out on the true wrist against ``v*``
  (how good the policy is; ground truth available in simulation only);
- ``td``: held-out relative TD error on 150 further transitions (the paper's
  cross-validation), and the mean error of the draws whose TD error is at most
  the median (the "resample when the TD error is large" remedy).

Run from the repository root: ``python benchmarks/wrist_value_accuracy.py [draws] [prefix]``;
with a label prefix only those settings run, and the other rows of the last run are kept if
that run had as many draws (else the partial run is refused: one table, one draw count).
Writes ``benchmarks/results/wrist_value_accuracy.md`` at ``MFAL_WRIST_EPS=0.1`` (the full
table), ``wrist_value_accuracy_eps<E>.md`` at other task scalings (the study's 0.15 by default).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path[:0] = [str(ROOT.parent), str(ROOT)]

import wrist_case as wc  # noqa: E402

from mfal.model_free import ModelFreeOracle  # noqa: E402

DRAWS = int(sys.argv[1]) if len(sys.argv) > 1 else 20
ONLY = sys.argv[2] if len(sys.argv) > 2 else ""  # run the settings whose label starts so
NAIVE = dict(n_eigenvectors=30, k=10, kernel_width=0.5, constant=True)
WIDE = dict(n_eigenvectors=60, k=30, kernel_width=0.6, constant=True)

NO_WINDUP_BOX = ([-0.6, -10.0], [1.0, 35.0])  # misses the expert's wind-up below -0.6 rad
BIG = dict(n_eigenvectors=100, k=30, kernel_width=0.6, constant=True, reference=300)
# QuadraticInControls over a Gaussian grid of states (wc.quadratic_grid), closed-form greedy step
GRID = dict(basis="grid", points=6, width=1.0)

DEFAULT = "grid 6x6 (x) quadratic in u, ridge 2e-2 (default)"
SETTINGS = [  # (label, basis options, oracle options, dt, horizon, state box)
    ("naive: 30 eigvecs, k=10, width 0.5, const, no clip", NAIVE, {"clip_values": False},
     0.02, 25, wc.STATE_BOX),
    ("naive without constant column, no clip", {**NAIVE, "constant": False},
     {"clip_values": False}, 0.02, 25, wc.STATE_BOX),
    ("60 eigvecs, k=30, width 0.6, no clip", WIDE, {"clip_values": False}, 0.02, 25,
     wc.STATE_BOX),
    ("60 eigvecs, k=30, width 0.6 (clip: default)", WIDE, {}, 0.02, 25, wc.STATE_BOX),
    ("  + ridge 1e-3", WIDE, {"ridge": 1e-3}, 0.02, 25, wc.STATE_BOX),
    ("  + 21x21 candidates", WIDE, {"candidates": 21}, 0.02, 25, wc.STATE_BOX),
    ("  + support radius 0.3", WIDE, {"support_radius": 0.3}, 0.02, 25, wc.STATE_BOX),
    ("  + cross-fit (double estimation)", WIDE, {"cross_fit": True}, 0.02, 25, wc.STATE_BOX),
    ("  + box missing the wind-up (q >= -0.6)", WIDE, {}, 0.02, 25, NO_WINDUP_BOX),
    ("  + dt 0.05, 10 backups", WIDE, {}, 0.05, 10, wc.STATE_BOX),
    ("  + dt 0.05, 10 backups, cross-fit", WIDE, {"cross_fit": True}, 0.05, 10, wc.STATE_BOX),
    ("L = 300, 100 eigvecs, k=30, width 0.6", BIG, {}, 0.02, 25, wc.STATE_BOX),
    ("grid 6x6 (x) quadratic in u, ridge 2e-2 (default)", GRID, {}, 0.02, 25, wc.STATE_BOX),
    ("grid + trend columns unpenalised", {**GRID, "penalise_trend": False}, {}, 0.02, 25,
     wc.STATE_BOX),
    ("grid + trend unpenalised, ridge 3e-2", {**GRID, "penalise_trend": False}, {"ridge": 3e-2},
     0.02, 25, wc.STATE_BOX),
    ("grid + ridge 1e-2", GRID, {"ridge": 1e-2}, 0.02, 25, wc.STATE_BOX),
    ("grid + ridge 3e-2", GRID, {"ridge": 3e-2}, 0.02, 25, wc.STATE_BOX),
    ("grid + ridge 5e-2", GRID, {"ridge": 5e-2}, 0.02, 25, wc.STATE_BOX),
    ("grid + grid 5x5", {**GRID, "points": 5}, {}, 0.02, 25, wc.STATE_BOX),
    ("grid + grid 7x7", {**GRID, "points": 7}, {}, 0.02, 25, wc.STATE_BOX),
    ("grid + bump width 0.8", {**GRID, "width": 0.8}, {}, 0.02, 25, wc.STATE_BOX),
    ("grid + no clip", GRID, {"clip_values": False}, 0.02, 25, wc.STATE_BOX),
    ("grid + cross-fit", GRID, {"cross_fit": True}, 0.02, 25, wc.STATE_BOX),
    ("grid + dt 0.05, 10 backups", GRID, {}, 0.05, 10, wc.STATE_BOX),
    ("grid + evaluation ridge 5e-2", GRID, {"evaluation_ridge": 5e-2}, 0.02, 25, wc.STATE_BOX),
    ("grid + Halton design", GRID, {"design": "halton"}, 0.02, 25, wc.STATE_BOX),
    ("grid + Halton design + evaluation ridge 5e-2", GRID,
     {"design": "halton", "evaluation_ridge": 5e-2}, 0.02, 25, wc.STATE_BOX),
    ("grid + Halton design + evaluation ridge 1e-1", GRID,
     {"design": "halton", "evaluation_ridge": 1e-1}, 0.02, 25, wc.STATE_BOX),
    ("grid + Halton design + trend unpenalised, ridge 3e-2", {**GRID, "penalise_trend": False},
     {"design": "halton", "ridge": 3e-2}, 0.02, 25, wc.STATE_BOX),
    ("grid + Halton design + trend unpenalised, ridge 3e-2, evaluation ridge 5e-2",
     {**GRID, "penalise_trend": False},
     {"design": "halton", "ridge": 3e-2, "evaluation_ridge": 5e-2}, 0.02, 25, wc.STATE_BOX),
]


def draw(seed, basis_opts, oracle_opts, dt, horizon, box, weights=wc.W_STAR):
    rng = np.random.default_rng(seed)
    opts = {"refine": 0, **oracle_opts}
    design = opts.pop("design", "uniform")
    data = wc.transitions(600, rng, state_box=box, dt=dt, design=design)
    held = wc.transitions(150, rng, state_box=box, dt=dt)
    basis = wc.value_basis(rng, basis_opts, box)
    orc = ModelFreeOracle(data, wc.BASIS, basis, wc.STARTS, horizon, wc.U_BOX, holdout=held,
                          **opts)
    t = time.perf_counter()
    v = orc(weights)
    call = time.perf_counter() - t
    return v, wc.rollout_values(orc, dt), orc.last.diagnostics["td_error"], call


def normalised(a, b):
    return float(np.mean(np.abs(a - b) / wc.RANGES))


def error_structure(rows, vstar) -> list[str]:
    """Signed errors over the draws, and their share in the span of ``dv*/dw`` (the two
    simplex directions ``w1 - w3`` and ``w2 - (w1 + w3) / 2``): only that part of an
    error can MWAL absorb by moving the weights."""
    names = ("v(w*) - v*", "LSTDf - MC of its policy", "MC of the policy - v*")
    parts = [np.array([(r[0] - vstar) / wc.RANGES for r in rows]),
             np.array([(r[0] - r[1]) / wc.RANGES for r in rows]),
             np.array([(r[1] - vstar) / wc.RANGES for r in rows])]
    h = 0.01
    J = np.stack([(wc.optimal_values(tuple(wc.W_STAR + h * d))
                   - wc.optimal_values(tuple(wc.W_STAR - h * d))) / (2 * h) / wc.RANGES
                  for d in (np.array([1.0, 0.0, -1.0]), np.array([-0.5, 1.0, -0.5]))], 1)
    Q = np.linalg.qr(J)[0]
    out = ["", "## Error structure of the default setting (signed, range-normalised)", "",
           f"Columns of `dv*/dw` along `w1 - w3` and `w2 - (w1 + w3) / 2` (central "
           f"differences, step {h}): {np.round(J[:, 0], 3).tolist()}, "
           f"{np.round(J[:, 1], 3).tolist()}; singular values "
           f"{np.round(np.linalg.svd(J, compute_uv=False), 3).tolist()}.", "",
           "| error | mean | sd | corr(vel., effort) | principal direction | its share of "
           "the squared error | share in span(`dv*/dw`) |", "|---|---|---|---|---|---|---|"]
    for name, E in zip(names, parts):
        _, sv, vt = np.linalg.svd(E, full_matrices=False)
        lead = vt[0] * np.sign(vt[0][np.argmax(np.abs(vt[0]))])
        inside = float(np.sum((E @ Q) ** 2) / np.sum(E ** 2))
        out.append(f"| {name} | {np.round(E.mean(0), 3).tolist()} "
                   f"| {np.round(E.std(0), 3).tolist()} "
                   f"| {np.corrcoef(E[:, 1], E[:, 2])[0, 1]:+.2f} | {np.round(lead, 2).tolist()} "
                   f"| {sv[0] ** 2 / np.sum(sv ** 2):.2f} | {inside:.2f} |")
    return out


def main() -> None:
    vstar = wc.optimal_values(dt=wc.DT, horizon=wc.HORIZON)  # cached per (dt, horizon)
    lines = ["# Wrist: accuracy of the model-free value oracle (issue 6)", "",
             f"M = 600 uniform transitions in the state box {wc.STATE_BOX} x [0, 1]^2 unless "
             f"stated, L = 125 uniform "
             f"reference samples, 11x11 candidate actions, no refinement unless stated; "
             f"{DRAWS} draws per row (seeds 0..{DRAWS - 1}). "
             f"Task scaling eps = {wc.EPS:g} (`MFAL_WRIST_EPS`). "
             f"v* = {np.round(vstar, 4).tolist()} (DMS optima on the true wrist, dt = 0.02; "
             "each row is scored against the optima at its own dt and horizon). "
             "`call [ms]` is the median oracle call of the run that wrote the row, under that "
             "run's load: rows written by different runs do not compare (the oracle's cost "
             "is `bench_model_free.py`'s). "
             "Errors are |.|/range with ranges (0.5, 30, 1), averaged over the 3 features; "
             "target <= 0.05.", "",
             "| setting | err v(w*) vs v*: mean +- sd | median | per feature (mean) "
             "| greedy policy MC vs v* | held-out TD | err, draws with TD <= median "
             "| corr(TD, err) | call [ms] |",
             "|---|---|---|---|---|---|---|---|---|"]
    # eps 0.1 (the study's scaling until 2026-12-13) has the full table; others their own file
    out = ROOT / "results" / ("wrist_value_accuracy.md" if wc.EPS == 0.1
                              else f"wrist_value_accuracy_eps{wc.EPS:g}.md")
    structure: list[str] = []
    kept = {}  # a partial run keeps the other settings' rows of the last full run
    if ONLY and not out.exists():
        raise SystemExit(f"{out.name} does not exist: run all rows first (a prefix run only "
                         f"replaces rows of a kept table)")
    if ONLY:
        old = out.read_text().splitlines()
        if f"; {DRAWS} draws per row" not in old[2]:  # not "120 draws" for 20
            raise SystemExit(f"{out.name} was written with another number of draws; run all "
                             f"rows, or give that number")
        marker = [i for i, line in enumerate(old) if line.startswith("## Error structure")]
        structure = [""] + old[marker[0]:] if marker else []
        kept = {line.split(" | ")[0][2:]: line for line in old
                if line.startswith("| ") and not line.startswith("| setting")}
    for label, bopt, oopt, dt, N, box in SETTINGS:
        if ONLY and not label.startswith(ONLY):
            if label in kept:
                lines.append(kept[label])
            continue
        rows = [draw(s, bopt, oopt, dt, N, box) for s in range(DRAWS)]
        ref = wc.optimal_values(dt=dt, horizon=N)
        err = np.array([normalised(r[0], ref) for r in rows])
        per = np.mean([np.abs(r[0] - ref) / wc.RANGES for r in rows], axis=0)
        mc = np.array([normalised(r[1], ref) for r in rows])
        td = np.array([r[2] for r in rows])
        low = err[td <= np.median(td)]
        corr = float(np.corrcoef(td, err)[0, 1])
        line = (f"| {label} | {err.mean():.3f} +- {err.std():.3f} | {np.median(err):.3f} "
                f"| {np.round(per, 3).tolist()} "
                f"| {mc.mean():.3f} | {td.mean():.3f} | {low.mean():.3f} | {corr:+.2f} "
                f"| {np.median([r[3] for r in rows]) * 1e3:.0f} |")
        lines.append(line)
        print(line, flush=True)
        if label == DEFAULT:
            structure = error_structure(rows, vstar)
            print("\n".join(structure), flush=True)
    done = sum(line.startswith("| ") and not line.startswith("| setting") for line in lines)
    if done < len(SETTINGS):  # say so rather than pass a partial table for the sweep
        lines += ["", f"{done} of the {len(SETTINGS)} settings have a row: the others were "
                  f"not run at this scaling."]
    out.write_text("\n".join(lines + structure) + "\n")


if __name__ == "__main__":
    main()
