"""Issue 8: the sensor study's learner, lever by lever (Table II on simulated recordings).

Each row runs ``mfal study sensors`` (every channel combination, the same trials and
seed) with the study's settings overridden as stated, and reports per combination the
mean learnt weights, the weight error ``||w - w*||`` and Table II's checks:

- ``pairs vs all``: the largest ``|mean w_pair - mean w_(u1,u2,u3)|`` (target <= 0.05);
- ``singles / pairs``: the single channels' deviation from all three, over the pairs'
  (target >= 2 for ``u1`` and ``u2``);
- ``u3 vs all``: the mixed channel's deviation from all three.

Run from the repository root: ``python benchmarks/sensors_levers.py [trials] [prefix]``
(default 3 trials; with a prefix only the rows whose label starts so run, the other rows of
the last run are kept).  Writes ``benchmarks/results/sensors.md``.
"""

from __future__ import annotations

import datetime
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))

from studies.runner import run_study  # noqa: E402
from studies.sensors import COMBINATIONS, SETTINGS, table_two_deviations  # noqa: E402

TRIALS = int(sys.argv[1]) if len(sys.argv) > 1 else 3
ONLY = sys.argv[2] if len(sys.argv) > 2 else ""
# settings overrides merge into the study's dicts: each row says what it turns off
LAPLACIAN = {"basis": "laplacian", "n_eigenvectors": 60, "k": 10, "kernel_width": 0.6,
             "reference": 125, "constant": True, "candidates": 5, "refine": 0}
# the study's basis as it was: no whitening, the greedy step over the box of channel ranges
GRID = {"basis": "quadratic_grid", "points": 6, "width": 1.0, "ridge": 2e-2,
        "whiten_controls": False, "action_candidates": None, "action_candidates_space": "action"}
RAW = {**SETTINGS["model_free"], "whiten_controls": False}  # the channels as recorded
# MWAL without cycle_tol, as the rows above the whitened ones were measured
ASIS = {"mwal": {"max_iterations": 150, "tol": 1e-6, "cycle_tol": None}}
OLD = {"model_free": LAPLACIAN, "babbling": {"anticorrelation": 0.0, "gain": 4.0},
       "subsample_space": "state-action", **ASIS}
ROWS = [  # (label, settings overrides)
    ("until 2026-12-14: Laplacian, independent babbling drives", OLD),
    ("grid 6x6 (x) quadratic in u", {**OLD, "model_free": GRID}),
    ("  + state-change subsample, 64 recorded-action candidates",
     {**OLD, "subsample_space": "state-change",
      "model_free": {**GRID, "action_candidates": 64}}),
    ("  + anticorrelated babbling (0.95, gain 8)",
     {"subsample_space": "state-change", "model_free": {**GRID, "action_candidates": 64},
      **ASIS}),
    ("  + grid 14x5", {"model_free": {**GRID, "points": [14, 5], "action_candidates": 64},
                       **ASIS}),
    ("  + candidates picked in the state-change space (the study's default until 2026-12-17)",
     {"model_free": RAW, **ASIS}),
    ("  + a 7 x 3 grid for the terms in u (u_points), ridge 1e-2",
     {"model_free": {**RAW, "u_points": [7, 3], "ridge": 1e-2}, **ASIS}),
    ("  + kd-tree (Poisson-disc) thinning instead of the grid subsample",
     {"subsample_method": "kdtree", "model_free": RAW, **ASIS}),
    ("  + task scaling eps = 0.15 (the wrist study's), grid subsample",
     {"eps": 0.15, "model_free": RAW, **ASIS}),
    ("  + task scaling eps = 0.2, grid subsample", {"eps": 0.2, "model_free": RAW, **ASIS}),
    ("  + whitened channels (mfal.channels: the fit is the same for any mixing; the study's "
     "default)", {}),
    ("  + whitened, ridge 5e-2", {"model_free": {**SETTINGS["model_free"], "ridge": 5e-2}}),
    ("  + whitened, ridge 1e-2", {"model_free": {**SETTINGS["model_free"], "ridge": 1e-2}}),
    ("  + whitened, a 7 x 3 grid for the terms in u (u_points)",
     {"model_free": {**SETTINGS["model_free"], "u_points": [7, 3]}}),
    ("  + whitened, task scaling eps = 0.15 (the wrist study's)", {"eps": 0.15}),
    ("  + whitened, simulated u3 = 1.3 (0.75 a1 + 0.25 a2) instead of (0.55, 0.45)",
     {"sensor": {"mixing": [[1.0, 0.05], [0.05, 1.0], [0.75, 0.25]]}}),
    ("  + whitened, sensor noise 0.01 instead of 0.02", {"sensor": {"noise_std": [0.01] * 3}}),
    ("  + whitened, noise-free sensors", {"sensor": {"noise_std": [0.0] * 3}}),
] + [(f"  + whitened, {n} recorded-action candidates instead of 64",
      {"model_free": {**SETTINGS["model_free"], "action_candidates": n}}) for n in (16, 256)]


def checks(methods: dict) -> tuple[float, float, float]:
    dev = table_two_deviations(methods)
    pairs = max(dev[m] for m in ("u1+u2", "u1+u3", "u2+u3"))
    # identical pairs (noise-free sensors) make the ratio infinite, not 1e10
    singles = min(dev["u1"], dev["u2"]) / pairs if pairs > 1e-9 else float("inf")
    return pairs, singles, dev["u3"]


def _version() -> str:
    """The code a row was measured with: the commit (``+`` if the tree differs) and the day,
    since a prefix run keeps rows that earlier code measured."""
    git, day = ["git", "-C", str(ROOT.parent)], datetime.date.today().isoformat()
    try:
        head = subprocess.run(git + ["rev-parse", "--short=7", "HEAD"], capture_output=True,
                              text=True)
        if head.returncode != 0:
            return f"unknown ({day})"
        # the results files a prefix run leaves uncommitted do not make the code "modified"
        dirty = subprocess.run(git + ["diff", "--quiet", "HEAD", "--", ".",
                                      ":!benchmarks/results"], capture_output=True).returncode
    except FileNotFoundError:  # no git on this machine
        return f"unknown ({day})"
    return f"{head.stdout.strip()}{'+' if dirty != 0 else ''} ({day})"


def main() -> None:
    out = ROOT / "results" / "sensors.md"
    head = ["# Sensor study (Table II): the learner's levers (issue 8)", "",
            f"`mfal study sensors`, {TRIALS} trials, seed 0, every combination on the same "
            f"simulated recordings per trial; w* = {SETTINGS['true_weights']}. Cells: mean "
            "learnt weights (w1, w2, w3) and the weight error ||w - w*|| (mean over trials). "
            "Checks: `pairs vs all` = max |mean w_pair - mean w_(u1,u2,u3)| (Table II: <= 0.05); "
            "`singles / pairs` = the smaller of u1's and u2's deviation from all three over "
            "the pairs' (>= 2); `u3 vs all` = the mixed channel's deviation.", "",
            "| setting | " + " | ".join(COMBINATIONS) + " | pairs vs all | singles / pairs "
            "| u3 vs all | time [s] | written at |", "|---" * (len(COMBINATIONS) + 6) + "|"]
    kept = {}
    if ONLY and out.exists():
        old = out.read_text().splitlines()
        if old[2] != head[2] or old[4] != head[4]:  # the same trial count and columns
            raise SystemExit(f"{out.name} was written with other settings or trial count; "
                             "run all rows, or give the same number of trials")
        kept = {line.split(" | ")[0][2:]: line for line in old
                if line.startswith("| ") and not line.startswith("| setting")}
    lines = list(head)
    written = _version()
    for label, overrides in ROWS:
        if ONLY and not label.startswith(ONLY):
            if label in kept:
                lines.append(kept[label])
            continue
        t = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            summary = run_study("sensors", trials=TRIALS, seed=0, out=tmp, jobs=2,
                                settings=overrides, progress=False)
        elapsed = time.perf_counter() - t
        methods = summary["methods"]
        cells = [f"({', '.join(f'{v:.2f}' for v in methods[m]['weights']['mean'])}) "
                 f"{methods[m]['weight_error']['mean']:.3f}" for m in COMBINATIONS]
        pairs, singles, u3 = checks(methods)
        line = (f"| {label} | " + " | ".join(cells)
                + f" | {pairs:.3f} | {singles:.2f} | {u3:.3f} | {elapsed:.0f} | {written} |")
        lines.append(line)
        print(line, flush=True)
    out.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
