"""Cost of one model-free oracle call (LSPIf + LSTDf), LQR and wrist; medians of repeats.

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
from timing import timed  # noqa: E402  (benchmarks/timing.py)

REPEATS = 7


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


def row(label, build, w):
    t0 = time.perf_counter()
    orc = build()
    setup = time.perf_counter() - t0
    call = timed(lambda: orc(w))
    return f"| {label} | {setup * 1e3:.1f} | {call * 1e3:.2f} |"


def main() -> None:
    lines = ["# Model-free oracle cost (`benchmarks/bench_model_free.py`)", "",
             f"One oracle call = LSPIf under `w` + LSTDf of its greedy policy for every feature. "
             f"Median of {REPEATS} calls after construction (construction = basis at samples, "
             "Cholesky of A, candidate features at the next/start states; `setup` is one "
             "construction, timed once, so it is noisier than `call`). 2-core machine, "
             "shared with other jobs.", "",
             "| case | setup [ms] | call [ms] |", "|---|---|---|"]
    w_lqr = np.array([0.8, 0.2])
    lines.append(row("LQR, paper polynomial, M=6, N=2", lambda: lqr_oracle("poly", 6), w_lqr))
    for M in (300, 600, 900):
        lines.append(row(f"LQR, Laplacian 61 feats, M={M}, N=2, 41 cand. + 1 refine",
                         lambda M=M: lqr_oracle("lap", M), w_lqr))
    ws = wrist_case.W_STAR
    for label, opts in (("6x6 value, 4x3 u part (114 feats, study basis, uniform draws)", {}),
                        ("6x6 value, 4x3 u part, cross-fit", {"cross_fit": True}),
                        ("6x6 (x) quadratic in u (234 feats, the study's before u_points)",
                         {"u_points": None, "ridge": 2e-2})):
        lines.append(row(f"wrist, grid {label}, M=600, N=25, closed-form greedy",
                         lambda o=opts: grid_oracle(**o), ws))
    for refine in (0, 2):
        lines.append(row(f"wrist, Laplacian 31 feats, M=600, N=25, 11x11 cand., refine={refine}",
                         lambda r=refine: wrist_case.oracle(600, refine=r), ws))
    wide = dict(n_eigenvectors=60, k=30, kernel_width=0.6)
    for label, opts in (("", {}), (", cross-fit", {"cross_fit": True})):
        lines.append(row(f"wrist, Laplacian 61 feats (k=30, width 0.6), M=600, N=25, refine=0"
                         f"{label}", lambda o=opts: wrist_case.oracle(600, refine=0,
                                                                      basis_options=wide, **o), ws))
    lines += ["", "## Growth (wrist, Laplacian 31 features, 11x11 candidates, refine=0)", "",
              "| M | N | setup [ms] | call [ms] |", "|---|---|---|---|"]
    for M, N in ((300, 25), (600, 25), (1200, 25), (2400, 25), (600, 10), (600, 50), (600, 100)):
        orc_time = row("", lambda M=M, N=N: wrist_case.oracle(M, horizon=N, refine=0), ws)
        lines.append(f"| {M} | {N} " + orc_time[3:])
    lines += ["", "## Growth (wrist, grid (x) quadratic in u, closed form; uniform draws)", "",
              "| M | N | setup [ms] | call [ms] |", "|---|---|---|---|"]
    for M, N in ((300, 25), (600, 25), (1200, 25), (2400, 25), (600, 10), (600, 50), (600, 100)):
        lines.append(f"| {M} | {N} " + row("", lambda M=M, N=N: grid_oracle(M, N), ws)[3:])
    out = ROOT / "results" / "model_free.md"
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
