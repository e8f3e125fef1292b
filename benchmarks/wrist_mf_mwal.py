"""Issue 6: MF-MWAL on the wrist with the model-free oracle (weight error, time per run).

Expert feature expectations ``ve`` are those of the DMS optima under ``w*`` from
the 5 starts (the demonstrations).  Each trial draws new auxiliary data (M = 600)
and reference samples, then runs :func:`mfal.mwal.mwal` (adaptive step rule,
ranges (0.5, 30, 1)) from uniform weights.  Needs ``mfal.mwal`` (the lead's MWAL loop).

Run from the repository root: ``python benchmarks/wrist_mf_mwal.py [trials] [label filter]``;
with a filter only the settings whose label contains it run. If the results file was
written by a full run with the same description (trials, task scaling, ...), the other
settings' rows of that run are kept; otherwise a filtered run only prints.
Writes ``benchmarks/results/wrist_mf_mwal.md``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path[:0] = [str(ROOT.parent), str(ROOT)]

import wrist_case as wc  # noqa: E402
from wrist_value_accuracy import GRID, WIDE  # noqa: E402

from mfal.model_free import ModelFreeOracle  # noqa: E402
from mfal.mwal import mwal  # noqa: E402

TRIALS = int(sys.argv[1]) if len(sys.argv) > 1 else 20
SETTINGS = [("graph Laplacian: 60 eigvecs, k=30, width 0.6 (clip: default)", WIDE, {}, wc.DT,
             wc.HORIZON),
            ("  + cross-fit", WIDE, {"cross_fit": True}, wc.DT, wc.HORIZON),
            ("  + dt 0.05, 10 backups", WIDE, {}, 0.05, 10),
            ("grid 6x6 (x) quadratic in u, ridge 2e-2 (default)", GRID, {}, wc.DT, wc.HORIZON),
            ("  + trend columns unpenalised", {**GRID, "penalise_trend": False}, {}, wc.DT,
             wc.HORIZON),
            ("  + M = 900", GRID, {"samples": 900}, wc.DT, wc.HORIZON),
            ("  + 5x5 grid", {**GRID, "points": 5}, {}, wc.DT, wc.HORIZON),
            ("  + cross-fit", GRID, {"cross_fit": True}, wc.DT, wc.HORIZON),
            ("  + MWAL returns the mean iterate", GRID, {"average": True}, wc.DT, wc.HORIZON),
            ("  + evaluation ridge 5e-2", GRID, {"evaluation_ridge": 5e-2}, wc.DT, wc.HORIZON),
            ("  + Halton design", GRID, {"design": "halton"}, wc.DT, wc.HORIZON)]
ONLY = sys.argv[2] if len(sys.argv) > 2 else ""  # run only the settings whose label has this


def trial(seed, basis_opts, oracle_opts, dt, horizon, ve):
    rng = np.random.default_rng(seed)
    oracle_opts = dict(oracle_opts)
    data = wc.transitions(oracle_opts.pop("samples", 600), rng, dt=dt,
                          design=oracle_opts.pop("design", "uniform"))
    average = oracle_opts.pop("average", False)
    basis = wc.value_basis(rng, basis_opts)
    t = time.perf_counter()
    orc = ModelFreeOracle(data, wc.BASIS, basis, wc.STARTS, horizon, wc.U_BOX,
                          **{"refine": 0, **oracle_opts})
    res = mwal(orc, ve, ranges=wc.RANGES, max_iterations=150, tol=1e-6, true_weights=wc.W_STAR,
               average=average)
    return res.weights, float(np.linalg.norm(res.weights - wc.W_STAR)), \
        time.perf_counter() - t, res.iterations


def header() -> list[str]:
    return ["# Wrist: MF-MWAL weight error (issue 6)", "",
            f"{TRIALS} trials (seeds 0..{TRIALS - 1}), M = 600, L = 125, 11x11 candidates, "
            f"task scaling eps = {wc.EPS:g}, state box {wc.STATE_BOX}, MWAL adaptive rule, "
            "<= 150 iterations, ranges (0.5, 30, 1); w* = "
            f"{wc.W_STAR.tolist()}; target ||w - w*|| <= 0.05 (paper 0.033 +- 0.021). "
            "Time = oracle construction + whole MWAL run, the median of the run that wrote "
            "the row, under that run's load: rows written by different runs do not compare "
            "(`bench_mwal.py` times MWAL against its peers). The expert's values are the DMS "
            "optima at each row's own dt and horizon.", "",
            "| setting | ||w - w*|| mean +- sd | median | mean w | time per run [s] (median) "
            "| iterations (median) |", "|---|---|---|---|---|---|"]


def main() -> None:
    lines = header()
    out = ROOT / "results" / "wrist_mf_mwal.md"
    kept = kept_rows(out, lines) if ONLY else None
    for i, (label, bopt, oopt, dt, horizon) in enumerate(SETTINGS):
        if ONLY not in label:
            if kept is not None:
                lines.append(kept[i])
            continue
        # the expert's values: its optima at the learner's steps (cached in wrist_case)
        ve = wc.optimal_values(dt=dt, horizon=horizon)
        rows = [trial(s, bopt, oopt, dt, horizon, ve) for s in range(TRIALS)]
        err = np.array([r[1] for r in rows])
        line = (f"| {label} | {err.mean():.3f} +- {err.std():.3f} | {np.median(err):.3f} "
                f"| {np.round(np.mean([r[0] for r in rows], axis=0), 3).tolist()} "
                f"| {np.median([r[2] for r in rows]):.1f} "
                f"| {np.median([r[3] for r in rows]):.0f} |")
        lines.append(line)
        print(line, flush=True)
    if not ONLY or kept is not None:
        out.write_text("\n".join(lines) + "\n")
    else:
        print(f"(filtered run: {out.name} has no full run of this description; not written)")


def kept_rows(out: Path, header: list[str]) -> list[str] | None:
    """The rows, in ``SETTINGS`` order, of the last full run in ``out`` if it has this
    run's header and one row per setting (labels repeat, so rows are matched by position)."""
    if not out.exists():
        return None
    old = out.read_text().splitlines()
    rows = old[len(header):]
    if old[:len(header)] != header or len(rows) != len(SETTINGS) or any(
            not row.startswith(f"| {label} |") for row, (label, *_) in zip(rows, SETTINGS)):
        return None
    return rows


if __name__ == "__main__":
    main()
