"""Cost of one model-free oracle call (LSPIf + LSTDf), LQR and wrist; medians of repeats.

Every case is built ``SETUPS`` times and called ``REPEATS`` times in interleaved rounds (each
case once per round), and reported also as a ratio to a peer timed in the same rounds.

Run from the repository root: ``python benchmarks/bench_model_free.py``.
Writes ``benchmarks/results/model_free.md``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path[:0] = [str(ROOT.parent), str(ROOT), str(ROOT.parent / "tests")]

from lqr_reference import DT as LQR_DT, HORIZON as LQR_N, MASS, START_STATES  # noqa: E402
import wrist_case  # noqa: E402

from mfal.bases import GraphLaplacian, Polynomial  # noqa: E402
from mfal.model_free import ModelFreeOracle  # noqa: E402
from models import point_mass  # noqa: E402
from ocp import quadratic_basis  # noqa: E402
from studies.auxiliary import auxiliary_transitions  # noqa: E402
from timing import Report  # noqa: E402  (benchmarks/timing.py)

REPEATS = 7     # calls per case (rounds)
SETUPS = 5      # constructions per case (rounds)
GROWTH = ((300, 25), (600, 25), (1200, 25), (2400, 25), (600, 10), (600, 50), (600, 100))
REF = ("wrist, grid 6x6 value, 4x3 u part (114 feats, study basis, uniform draws), M=600, N=25, "
       "closed-form greedy")


def lqr_oracle(kind: str, samples: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    data = auxiliary_transitions(point_mass(mass=MASS), LQR_DT, samples, rng,
                                 state_box=([-3.5, -4], [3.5, 4]), control_box=([-6], [6]))
    box = ([-3.5, -4, -6], [3.5, 4, 6])
    if kind == "poly":
        return ModelFreeOracle(data, quadratic_basis(), Polynomial.paper_lqr(scale=box),
                               START_STATES, LQR_N, (-np.inf, np.inf))
    basis = GraphLaplacian(60, 30, 0.6, reference=125, rng=rng, scale=box, constant=True)
    return ModelFreeOracle(data, quadratic_basis(), basis, START_STATES, LQR_N, ([-6], [6]),
                           candidates=41, refine=1)


def grid_oracle(samples=600, horizon=wrist_case.HORIZON, seed=0, u_points=(4, 3), ridge=1e-2,
                **options):
    """The wrist study's default: a 6 x 6 Gaussian state grid for the value and a 4 x 3 one
    times (u, u u^T), closed form; ``u_points=None, ridge=2e-2`` is the earlier default."""
    rng = np.random.default_rng(seed)
    data = wrist_case.transitions(samples, rng)
    return ModelFreeOracle(data, wrist_case.BASIS, wrist_case.quadratic_grid(u_points=u_points),
                           wrist_case.STARTS, horizon, wrist_case.U_BOX, ridge=ridge, **options)


def measure(cases: dict) -> dict:
    """``{key: (build, w)}`` -> ``{key: (median setup [s], median call [s])}``, in rounds:
    load changes on the shared machine then hit every case alike."""
    setups, calls, oracles = {k: [] for k in cases}, {k: [] for k in cases}, {}
    for _ in range(SETUPS):
        for key, (build, _) in cases.items():
            oracles.pop(key, None)              # free the last one before timing a build
            t0 = time.perf_counter()
            oracles[key] = build()
            setups[key].append(time.perf_counter() - t0)
    for _ in range(REPEATS):
        for key, (_, w) in cases.items():
            t0 = time.perf_counter()
            oracles[key](w)
            calls[key].append(time.perf_counter() - t0)
    return {k: (float(np.median(setups[k])), float(np.median(calls[k]))) for k in cases}


def cells(times: tuple, ref: tuple) -> str:
    return (f"{times[0] * 1e3:.1f} | {times[1] * 1e3:.2f} | {times[0] / ref[0]:.2f} | "
            f"{times[1] / ref[1]:.2f} |")


def main() -> None:
    w_lqr, ws = np.array([0.8, 0.2]), wrist_case.W_STAR
    cases = {"LQR, paper polynomial, M=6, N=2": (lambda: lqr_oracle("poly", 6), w_lqr)}
    for M in (300, 600, 900):
        cases[f"LQR, Laplacian 61 feats, M={M}, N=2, 41 cand. + 1 refine"] = (
            lambda M=M: lqr_oracle("lap", M), w_lqr)
    for label, opts in (("6x6 value, 4x3 u part (114 feats, study basis, uniform draws)", {}),
                        ("6x6 value, 4x3 u part, cross-fit", {"cross_fit": True}),
                        ("6x6 (x) quadratic in u (234 feats, the study's before u_points)",
                         {"u_points": None, "ridge": 2e-2})):
        cases[f"wrist, grid {label}, M=600, N=25, closed-form greedy"] = (
            lambda o=opts: grid_oracle(**o), ws)
    for refine in (0, 2):
        cases[f"wrist, Laplacian 31 feats, M=600, N=25, 11x11 cand., refine={refine}"] = (
            lambda r=refine: wrist_case.oracle(600, refine=r), ws)
    wide = dict(n_eigenvectors=60, k=30, kernel_width=0.6)
    for label, opts in (("", {}), (", cross-fit", {"cross_fit": True})):
        cases[f"wrist, Laplacian 61 feats (k=30, width 0.6), M=600, N=25, refine=0{label}"] = (
            lambda o=opts: wrist_case.oracle(600, refine=0, basis_options=wide, **o), ws)
    for M, N in GROWTH:
        cases[("lap", M, N)] = (lambda M=M, N=N: wrist_case.oracle(M, horizon=N, refine=0), ws)
        cases[("grid", M, N)] = (lambda M=M, N=N: grid_oracle(M, N), ws)
    t0 = time.perf_counter()
    res = measure(cases)
    out = Report(ROOT / "results" / "model_free.md")
    out("# Model-free oracle cost (`benchmarks/bench_model_free.py`)")
    out()
    out(f"One oracle call = LSPIf under `w` + LSTDf of its greedy policy for every feature. "
        f"`call`: median of {REPEATS} calls; `setup`: median of {SETUPS} constructions (basis at "
        "samples, Cholesky of A, candidate features at the next/start states). All cases of "
        "all tables are timed in interleaved rounds (each case once per round, builds first, "
        "then calls), so the ratios compare peers under the same load; absolute times move "
        "by 2x between runs on this 2-core machine, shared with other jobs. `/ ref`: ratio "
        "to the reference row (the study's grid basis, marked **ref**). Setups are noisier "
        "than calls: ~1.5x between runs for the Laplacian ones, up to 3x for the grid ones "
        "(8-25 ms, bimodal here: OpenBLAS's 2 threads against other jobs; 6-8 ms with one).")
    out()
    out("| case | setup [ms] | call [ms] | setup / ref | call / ref |")
    out("|---|---|---|---|---|")
    for key in cases:
        if isinstance(key, str):
            out(f"| {key}{' **ref**' if key == REF else ''} | {cells(res[key], res[REF])}")
    for kind, title in (("lap", "wrist, Laplacian 31 features, 11x11 candidates, refine=0"),
                        ("grid", "wrist, grid 6x6 value, 4x3 u part (114 feats, study basis), "
                                 "closed form; uniform draws")):
        out()
        out(f"## Growth ({title})")
        out()
        out("dt = 0.02 s throughout (N longer = a longer horizon in time). Ratios to the "
            "M = 600, N = 25 row.")
        out()
        out("| M | N | setup [ms] | call [ms] | setup / (600, 25) | call / (600, 25) |")
        out("|---|---|---|---|---|---|")
        for M, N in GROWTH:
            out(f"| {M} | {N} | {cells(res[(kind, M, N)], res[(kind, 600, 25)])}")
    out.save()
    print(f"\n({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
