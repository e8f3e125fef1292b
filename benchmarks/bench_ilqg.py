"""ILQG speed and accuracy against peers, measured side by side in one process.

Run from the repository root: ``python benchmarks/bench_ilqg.py [--quick]``.
Prints tables and writes ``benchmarks/results/ilqg.md``.  Times are medians
after a warm-up solve (compiled functions built and cached first).

(a) wrist and MACCEPA hitting tasks (5 starts, N = 25; the task scaling of
    studies/wrist.py and that of notes.md): ILQG vs DMS (IPOPT) cost and median
    solve time.
(b) LQR nx = 4, nu = 2, N = 100: crocoddyl ``ActionModelLQR`` + ``SolverDDP``
    vs the same problem as a Plant with Euler steps and a quadratic CostBasis.
(c) time per ILQG iteration vs horizon and vs state size.
(d) warm vs cold starts along a sequence of nearby weight vectors.
(e) ablation: the node-wise shift of non-PD ``Q_uu`` on MACCEPA.
(f) build time of the passes: SX flattening vs gcc (cold and cached on disk).
(g) compile flags: the reassociating passes against strict IEEE order (same solves).
"""

from __future__ import annotations

import os
import platform
import statistics
import sys
import tempfile
import time

import casadi as ca
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from models import maccepa, wrist
from models.plant import Plant
from ocp import OCP, CostBasis, hitting_basis, solve_dms, solve_ilqg

QUICK = "--quick" in sys.argv
REPEATS = 3 if QUICK else 7
STARTS = np.deg2rad([-20.0, -10.0, 0.0, 10.0, 20.0])
W_HIT = np.array([0.6, 0.02, 0.38])
# (basis, weights): studies/wrist.py's scaling (eps 0.15, Z 0.01) and notes.md's (eps 0.01, Z 0.005)
TASKS = {"study": (hitting_basis(np.deg2rad(30.0), 0.01, 0.15), np.array([0.5, 0.03, 0.47])),
         "notes": (hitting_basis(), W_HIT)}
lines: list[str] = []


def out(text: str = "") -> None:
    print(text, flush=True)
    lines.append(text)


def median_time(solve, repeats=REPEATS):
    solve()  # warm-up: builds and caches the compiled functions
    times, result = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = solve()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), result


def interleaved_medians(solves, repeats=REPEATS):
    """Median time and last result of each solve, the peers timed in turn in each round.

    The peers alternate (A, B, C, A, B, C, ...) rather than run in blocks, so that a busy
    spell of the shared machine slows every peer of a round alike.  Each timed solve
    follows an untimed one of the same solver: the CPU caches then hold that solver's code
    and data, as in a run of repeated solves (MWAL).  Timed straight after IPOPT, an ILQG
    solve took 0.1-0.2 ms longer (12-25 % on these tasks; DMS's times did not move).
    """
    results = [solve() for solve in solves]  # warm-up: builds and caches compiled functions
    times = [[] for _ in solves]
    for _ in range(repeats):
        for i, solve in enumerate(solves):
            solve()  # refill the caches after the other peers' solves
            t0 = time.perf_counter()
            results[i] = solve()
            times[i].append(time.perf_counter() - t0)
    return [(statistics.median(t), r) for t, r in zip(times, results)]


def hitting_problem(plant, q0, weights=W_HIT, basis=None):
    x0 = [q0, 0.0] if plant.nx == 2 else [q0, 0.0, q0, 0.0, 0.0, 0.0]
    return OCP(plant, basis or hitting_basis(), weights, x0, 0.02, 25)


def bench_hitting():
    out("## (a) Hitting task, N = 25: ILQG vs DMS (IPOPT)\n")
    out("ILQG options: wrist defaults; MACCEPA `second_order='rhs'`. Default = the passes "
        "compiled with gcc (on-disk cache; build time below); 'SX' = `compile=False`, "
        "CasADi's SX virtual machine. DMS (`solve_dms`, the default) evaluates its NLP in "
        "CasADi's virtual machine; 'DMS JIT' = `solve_dms(compile=True)`, the NLP's functions "
        "compiled by gcc (IPOPT's own linear algebra is native in both). The speed-up "
        "columns are DMS over ILQG, DMS JIT over ILQG, and DMS over ILQG SX (both in the VM). "
        "Task scaling 'study' = studies/wrist.py (eps 0.15, "
        "Z 0.01, w = (0.5, 0.03, 0.47)); 'notes' = notes.md (eps 0.01, Z 0.005, "
        "w = (0.6, 0.02, 0.38)).\n")
    out("| task | plant | q0 [deg] | DMS cost | ILQG cost | rel. diff | DMS it | ILQG it | "
        "DMS [ms] | DMS JIT [ms] | ILQG [ms] | ILQG SX [ms] | speed-up | vs JIT | "
        "speed-up SX |")
    out("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    ratios = {}
    for task, (basis, weights) in TASKS.items():
        for plant, options in ((wrist(), {}), (maccepa(), {"second_order": "rhs"})):
            name = f"{task} {plant.name}"
            ratios[name] = ([], [], [])
            t0 = time.perf_counter()  # a fresh disk cache: the true gcc cost, once per structure
            solve_ilqg(hitting_problem(plant, 0.0, weights, basis), cache_dir=tempfile.mkdtemp(),
                       **options)
            build = time.perf_counter() - t0
            for q0 in STARTS:
                problem = hitting_problem(plant, q0, weights, basis)
                (t_dms, dms), (t_jit, _), (t_c, ilqg), (t_sx, ilqg_sx) = interleaved_medians([
                    lambda p=problem: solve_dms(p),
                    lambda p=problem: solve_dms(p, compile=True),
                    lambda p=problem, o=options: solve_ilqg(p, **o),
                    lambda p=problem, o=options: solve_ilqg(p, compile=False, **o)])
                # C rounds differently from the SX VM: iteration counts may differ slightly
                its = (f"{ilqg.iterations}" if ilqg_sx.iterations == ilqg.iterations
                       else f"{ilqg.iterations} (SX {ilqg_sx.iterations})")
                ratios[name][0].append(t_dms / t_c)
                ratios[name][1].append(t_jit / t_c)
                ratios[name][2].append(t_dms / t_sx)
                out(f"| {task} | {plant.name} | {np.rad2deg(q0):.0f} | {dms.cost:.6f} | "
                    f"{ilqg.cost:.6f} | {(ilqg.cost - dms.cost) / abs(dms.cost):+.1e} | "
                    f"{dms.iterations} | {its} | {t_dms * 1e3:.1f} | {t_jit * 1e3:.1f} | "
                    f"{t_c * 1e3:.1f} | {t_sx * 1e3:.1f} | {t_dms / t_c:.1f}x | "
                    f"{t_jit / t_c:.1f}x | {t_dms / t_sx:.1f}x |")
            ratios[name] += (build,)
    for name, (rc, rj, r, build) in ratios.items():
        out(f"\n{name}: median speed-up {statistics.median(rc):.1f}x over DMS (default, compiled "
            f"C; cold build incl. gcc {build:.1f} s once per structure, then cached on disk), "
            f"{statistics.median(rj):.1f}x over DMS with its NLP compiled, "
            f"{statistics.median(r):.1f}x (both in the SX virtual machine) -- target >= 20x")


def lqr_pair(nx=4, nu=2, horizon=100, dt=0.01, seed=0):
    """One random LQR, as crocoddyl models and as a Plant + CostBasis with the same cost."""
    rng = np.random.default_rng(seed)
    A = np.eye(nx) + dt * rng.normal(size=(nx, nx))
    B = dt * rng.normal(size=(nx, nu))
    Q = np.diag(rng.uniform(0.5, 2.0, nx))
    R = np.diag(rng.uniform(0.1, 1.0, nu))
    QT = np.diag(rng.uniform(5.0, 10.0, nx))
    x0 = rng.normal(size=nx)
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    # Euler step x + dt * xdot reproduces x_next = A x + B u exactly
    plant = Plant(f"lqr{nx}", x, u, ca.mtimes(ca.DM((A - np.eye(nx)) / dt), x)
                  + ca.mtimes(ca.DM(B / dt), u), (np.full(nu, -np.inf), np.full(nu, np.inf)))
    # crocoddyl's stage cost 0.5 x'Qx + 0.5 u'Ru per step; features are rates (times dt)
    basis = CostBasis(terminal={"terminal": lambda x: 0.5 * ca.bilin(ca.DM(QT), x, x)},
                      running={"state": lambda x, u, xd: 0.5 * ca.bilin(ca.DM(Q), x, x) / dt,
                               "control": lambda x, u, xd: 0.5 * ca.bilin(ca.DM(R), u, u) / dt},
                      name="lqr")
    problem = OCP(plant, basis, [1.0, 1.0, 1.0], x0, dt, horizon, integrator="euler")
    return problem, (A, B, Q, R, QT, x0)


def bench_crocoddyl():
    import crocoddyl

    out("\n## (b) LQR nx = 4, nu = 2, N = 100: ILQG vs crocoddyl SolverDDP\n")
    problem, (A, B, Q, R, QT, x0) = lqr_pair()
    nx, nu = A.shape[0], B.shape[1]
    # x_next = A x + B u, cost 0.5 x'Qx + 0.5 u'Ru (+ x'N u + q'x + r'u, all zero here)
    running, terminal = (crocoddyl.ActionModelLQR(A, B, Qm, R, np.zeros((nx, nu)), np.zeros(nx),
                                                  np.zeros(nx), np.zeros(nu)) for Qm in (Q, QT))
    shooting = crocoddyl.ShootingProblem(x0, [running] * problem.horizon, terminal)
    shooting.nthreads = 1  # single-threaded like ILQG; OpenMP threads thrash on 2 shared cores
    ddp = crocoddyl.SolverDDP(shooting)

    def croc():
        ddp.solve([], [], 100)
        return ddp

    variants = (("ILQG fused chunks, SX VM", {"fused": True, "compile": False}),
                ("ILQG fused chunks, compiled C", {"fused": True}),
                ("ILQG buffered loop, SX VM", {"compile": False}),
                ("ILQG buffered loop, compiled C (default)", {}))
    (t_c, _), *timed = interleaved_medians(
        [croc] + [lambda o=options: solve_ilqg(problem, **o) for _, options in variants],
        REPEATS * 3)
    out("| solver | cost | iterations | median solve [ms] | ratio to crocoddyl |")
    out("|---|---|---|---|---|")
    out(f"| crocoddyl SolverDDP | {ddp.cost:.10f} | {ddp.iter} | {t_c * 1e3:.3f} | 1 |")
    for (label, _), (t_i, res) in zip(variants, timed):
        rel = abs(res.cost - ddp.cost) / abs(ddp.cost)
        u_err = np.abs(res.u - np.array(ddp.us)).max()
        out(f"| {label} | {res.cost:.10f} | {res.iterations} | {t_i * 1e3:.3f} | "
            f"{t_i / t_c:.2f} |")
    out(f"\nlast row: relative cost difference {rel:.1e} (target 1e-6), max |u - u_croc| "
        f"{u_err:.1e}. Time ratio target <= 1.5 (goal 1.0).")


def bench_scaling():
    out("\n## (c) Time per ILQG iteration vs horizon (wrist hitting at the notes' scaling, "
        "q0 = -20 deg, dt = 0.5 s / N, default compiled C)\n")
    out("`marginal` = (solve of up to 30 iterations - solve of 1) / (the difference in "
        "iterations): the per-solve overhead (the first rollout, set-up, the result) taken "
        "out; `mean` = solve / iterations.\n")
    out("| N | iterations | solve [ms] | marginal per iteration [us] | mean per iteration [us] |")
    out("|---|---|---|---|---|")
    plant = wrist()
    for N in (25, 50, 100, 200):
        problem = OCP(plant, hitting_basis(), W_HIT, [STARTS[0], 0.0], 0.5 / N, N)
        (t1, one), (t30, res) = interleaved_medians([
            lambda p=problem: solve_ilqg(p, max_iterations=1),
            lambda p=problem: solve_ilqg(p, max_iterations=30)])
        extra = res.iterations - one.iterations
        marginal = f"{(t30 - t1) / extra * 1e6:.0f}" if extra > 0 else "-"
        out(f"| {N} | {res.iterations} | {t30 * 1e3:.1f} | {marginal} | "
            f"{t30 / max(res.iterations, 1) * 1e6:.0f} |")
    out("\n### vs state size (random LQR, nu = 2, N = 100, one iteration + convergence check)\n")
    out("| nx | solve [ms] |")
    out("|---|---|")
    for nx in (2, 4, 8, 16):
        problem, _ = lqr_pair(nx=nx)
        t, res = median_time(lambda p=problem: solve_ilqg(p))
        out(f"| {nx} | {t * 1e3:.3f} |")


def bench_warm():
    out("\n## (d) Warm vs cold starts along nearby weight vectors (wrist at the notes' "
        "scaling, q0 = 0, compiled C)\n")
    plant = wrist()
    rng = np.random.default_rng(1)
    weights = [W_HIT]
    for _ in range(9):  # a random walk on the simplex, steps of about 1-2 %
        w = np.abs(weights[-1] * np.exp(0.05 * rng.normal(size=3)))
        weights.append(w / w.sum())
    out("| k | weights | cold it | warm it | cold [ms] | warm [ms] | cost diff |")
    out("|---|---|---|---|---|---|---|")
    previous = solve_ilqg(hitting_problem(plant, 0.0, weights[0]))
    cold_it, warm_it, cold_t, warm_t = [], [], [], []
    for k, w in enumerate(weights[1:], 1):
        problem = hitting_problem(plant, 0.0, w)
        cold = solve_ilqg(problem)
        warm = solve_ilqg(problem, initial_guess=previous)
        cold_it.append(cold.iterations), warm_it.append(warm.iterations)
        cold_t.append(cold.solve_time), warm_t.append(warm.solve_time)
        out(f"| {k} | {np.round(w, 3).tolist()} | {cold.iterations} | {warm.iterations} | "
            f"{cold.solve_time * 1e3:.1f} | {warm.solve_time * 1e3:.1f} | "
            f"{(warm.cost - cold.cost) / abs(cold.cost):+.1e} |")
        previous = warm
    out(f"\nmedian iterations cold {statistics.median(cold_it)} / warm "
        f"{statistics.median(warm_it)}; median time cold {statistics.median(cold_t) * 1e3:.1f} ms"
        f" / warm {statistics.median(warm_t) * 1e3:.1f} ms")


def bench_ablation():
    out("\n## (e) Ablation on MACCEPA at the notes' scaling (compiled C, 5 starts): node-wise "
        "shift vs failing passes\n")
    out("| q0 [deg] | it (shift) | it (no shift) | failed passes (no shift) | "
        "[ms] shift | [ms] no shift |")
    out("|---|---|---|---|---|---|")
    base = {"second_order": "rhs"}
    times = ([], [])
    for q0 in STARTS:
        problem = hitting_problem(maccepa(), q0)
        (t_on, on), (t_off, off) = interleaved_medians([
            lambda p=problem: solve_ilqg(p, **base),
            lambda p=problem: solve_ilqg(p, node_shift=False, **base)])
        times[0].append(t_on), times[1].append(t_off)
        failed = sum("note" in entry for entry in off.log)
        out(f"| {np.rad2deg(q0):.0f} | {on.iterations} | {off.iterations} | {failed} | "
            f"{t_on * 1e3:.1f} | {t_off * 1e3:.1f} |")
    out(f"\nmedian time with shift {statistics.median(times[0]) * 1e3:.1f} ms, without "
        f"{statistics.median(times[1]) * 1e3:.1f} ms")


def bench_build():
    from ocp import ilqg_build

    out("\n## (f) Build time per problem structure (once per process; the default compiles)\n")
    out("| problem | SX flattened (`compile=False`) [s] | C, cold disk cache [s] | "
        "C, cached on disk [s] |")
    out("|---|---|---|---|")
    basis, weights = TASKS["study"]
    cases = (("wrist hitting", hitting_problem(wrist(), 0.0, weights, basis), {}),
             ("MACCEPA hitting, rhs", hitting_problem(maccepa(), 0.0, weights, basis),
              {"second_order": "rhs"}),
             ("LQR nx 4, N 100", lqr_pair()[0], {}))
    for label, problem, options in cases:
        where, times = tempfile.mkdtemp(), []
        for kw in ({"compile": False}, {"cache_dir": where}, {"cache_dir": where}):
            ilqg_build._CACHE.clear()  # the in-process cache would hide the build
            t0 = time.perf_counter()
            ilqg_build.build_ilqg(problem, **options, **kw)
            times.append(time.perf_counter() - t0)
        out(f"| {label} | {times[0]:.2f} | {times[1]:.2f} | {times[2]:.2f} |")


def bench_flags():
    from ocp import ilqg_gcc

    out("\n## (g) Compile flags: the default against strict IEEE order and against "
        "interposable helpers\n")
    default = ilqg_gcc.FLAGS
    variants = {  # each without one part of the default
        "strict IEEE order": ("-O2", "-march=native", "-fno-semantic-interposition"),
        "interposable helpers": tuple(f for f in default if f != "-fno-semantic-interposition")}
    out(f"Default `{' '.join(default)}`; 'strict IEEE order' = "
        f"`{' '.join(variants['strict IEEE order'])}` (no reassociation or reciprocals); "
        "'interposable helpers' = the default without `-fno-semantic-interposition` (CasADi's "
        "global helpers such as `casadi_sq` called through the PLT). Each built into its own "
        f"disk cache, solves alternated, median of {REPEATS} per start; speed-up = the "
        "variant's time over the default's.\n")
    out("| task | plant | against | speed-up per start | median | max rel. cost diff | "
        "iterations |")
    out("|---|---|---|---|---|---|---|")
    flags = {"default": default, **variants}
    for task, (basis, weights) in TASKS.items():
        for plant, options in ((wrist(), {}), (maccepa(), {"second_order": "rhs"})):
            caches = {k: tempfile.mkdtemp() for k in flags}
            ratios = {k: [] for k in variants}
            diffs = {k: [] for k in variants}
            same = dict.fromkeys(variants, True)
            for q0 in STARTS:
                problem = hitting_problem(plant, q0, weights, basis)
                res, times = {}, {k: [] for k in flags}
                for k in flags:  # the flags are read when a structure is compiled
                    ilqg_gcc.FLAGS = flags[k]
                    res[k] = solve_ilqg(problem, cache_dir=caches[k], **options)
                ilqg_gcc.FLAGS = default
                for _ in range(REPEATS):
                    for k in flags:
                        t0 = time.perf_counter()
                        solve_ilqg(problem, cache_dir=caches[k], **options)
                        times[k].append(time.perf_counter() - t0)
                for k in variants:
                    ratios[k].append(statistics.median(times[k]) /
                                     statistics.median(times["default"]))
                    diffs[k].append(abs(res["default"].cost - res[k].cost) / abs(res[k].cost))
                    same[k] &= res["default"].iterations == res[k].iterations
            for k in variants:
                out(f"| {task} | {plant.name} | {k} | "
                    f"{', '.join(f'{r:.2f}' for r in ratios[k])} | "
                    f"{statistics.median(ratios[k]):.2f}x | {max(diffs[k]):.1e} | "
                    f"{'same' if same[k] else 'differ'} |")


def main():
    out("# ILQG benchmarks\n")
    out(f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores (shared "
        f"with other jobs, timings noisy), Python {platform.python_version()}, "
        f"CasADi {ca.__version__}. Medians of {REPEATS} solves after a warm-up "
        f"({3 * REPEATS} in (b); (d) times single solves); in (a), (b), (c) and (e) the peers "
        "are timed in turn, round by round, not in blocks.\n")
    bench_hitting()
    bench_crocoddyl()
    bench_scaling()
    bench_warm()
    bench_ablation()
    bench_build()
    bench_flags()
    os.makedirs(os.path.join(os.path.dirname(__file__), "results"), exist_ok=True)
    # a --quick run must not overwrite the kept full table
    name = "ilqg_quick.md" if QUICK else "ilqg.md"
    with open(os.path.join(os.path.dirname(__file__), "results", name), "w") as fh:
        fh.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
