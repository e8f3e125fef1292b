"""The ``mfal`` command: solve OCPs, run studies, learn from recordings, reproduce the paper."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .cli_learn import add_learn_parser

__all__ = ["main"]

PLANTS = ("wrist", "maccepa", "point-mass")
# the default cost weights of `mfal solve`: hitting basis, and the point mass's eq. (13)
HITTING_WEIGHTS, POINT_MASS_WEIGHTS = [0.6, 0.02, 0.38], [0.8, 0.2]


def _plant_problem(name: str, weights, q0_deg: float, dt: float, horizon: int):
    import models
    import ocp

    if name == "point-mass":
        plant, basis = models.point_mass(), ocp.quadratic_basis()
        x0 = [q0_deg, 0.0]                       # q0 in metres here
    else:
        _check_start(name, q0_deg)
        plant = models.wrist() if name == "wrist" else models.maccepa()
        basis = ocp.hitting_basis()
        q0 = np.deg2rad(q0_deg)
        x0 = [q0, 0.0] if name == "wrist" else [q0, 0.0, q0, 0.0, 0.0, 0.0]
    return ocp.OCP(plant, basis, weights, x0, dt, horizon)


def _check_start(name: str, q0_deg: float) -> None:
    """Refuse joint starts the models do not describe: MACCEPA starts with its equilibrium
    servo at ``q0``, which reaches only its range; the wrist model has no joint limit and
    would still plan from beyond a human's range of motion, meaninglessly."""
    from models.maccepa import MaccepaParameters

    if not np.isfinite(q0_deg):
        raise ValueError(f"--q0: must be a finite angle in degrees, got {q0_deg:g}")
    if name == "wrist":
        limit, why = 90.0, "a human wrist moves within about -70 to +80 deg"
    else:
        limit = float(np.rad2deg(MaccepaParameters().u1_max))
        why = f"MACCEPA's equilibrium servo starts at q0 and reaches ±{limit:g} deg"
    if abs(q0_deg) > limit:
        raise ValueError(f"--q0: {q0_deg:g} deg is outside [-{limit:g}, {limit:g}] deg ({why})")


def cmd_solve(args: argparse.Namespace) -> int:
    """``mfal solve``: one OCP on a plant by ILQG or DMS; prints the result, 0 on success."""
    from mfal.model_based import get_solver

    default_w = POINT_MASS_WEIGHTS if args.plant == "point-mass" else HITTING_WEIGHTS
    try:
        if args.weights is not None:
            _check_weights(args.weights)
        if args.plot is not None:
            _check_plot_path(args.plot)
        problem = _plant_problem(args.plant, args.weights or default_w, args.q0, args.dt,
                                 args.horizon)
    except ValueError as exc:
        # the OCP names its field "weights"; the user typed --weights
        message = str(exc)
        print(f"error: {'--' if message.startswith('weights:') else ''}{message}",
              file=sys.stderr)
        return 2
    from .plants import MACCEPA_ILQG_OPTIONS

    options = MACCEPA_ILQG_OPTIONS if args.plant == "maccepa" and args.solver == "ilqg" else {}
    result = get_solver(args.solver)(problem, **options)
    names = problem.basis.names
    print(f"{problem.plant.name} / {result.solver}: {result.message} "
          f"(success={result.success}, {result.iterations} iterations, "
          f"{1e3 * result.solve_time:.1f} ms)")
    print(f"cost = {result.cost:.6g}")
    for n, v, w in zip(names, result.features, problem.weights):
        print(f"  {n:>10s}: xi = {v: .6g}   w = {w:.4g}")
    if args.plant == "point-mass" and args.q0 == 0.0:  # x0 = (q0, 0): the target, at rest
        print("note: the start (q = 0 m, at rest) is the target, so it is already the "
              "optimum; give another start with --q0, e.g. --q0 1")
    if args.plant != "point-mass":
        print(f"  q(T) = {np.rad2deg(result.x[-1, 0]):.2f} deg, "
              f"qdot(T) = {result.x[-1, 1]:.2f} rad/s")
    if args.plot:
        from .report import plot_solution
        try:
            print(f"plot: {plot_solution(problem, result, args.plot)}")
        except OSError as err:  # checked up front, but a folder may still refuse the file
            print(f"error: plot: cannot write {args.plot!r} ({err})", file=sys.stderr)
            return 2
    return 0 if result.success else 1


def _check_weights(weights) -> None:
    """Refuse weights that make the OCP reward a cost feature, or weigh nothing."""
    bad = [w for w in weights if not (np.isfinite(w) and w >= 0)]
    if bad:
        raise ValueError(f"--weights: each must be finite and >= 0 (a negative weight rewards "
                         f"its cost feature), got {', '.join(map(str, bad))}")
    if not any(weights):
        raise ValueError("--weights: all zero; give at least one positive weight")


def _check_plot_path(path: str) -> None:
    """Refuse a plot path before the solve, not after it (matplotlib picks by suffix)."""
    from matplotlib.backend_bases import FigureCanvasBase

    target = Path(path)
    formats = FigureCanvasBase.get_supported_filetypes()
    if target.suffix.lstrip(".").lower() not in formats:
        raise ValueError(f"plot: {path!r} needs a figure suffix, one of "
                         f"{', '.join('.' + f for f in sorted(formats))}")
    if not target.resolve().parent.is_dir():
        raise ValueError(f"plot: folder {str(target.parent)!r} does not exist")


def _interrupted(out) -> int:
    print(f"interrupted; the finished trials are saved under {out}/trials, and the same "
          f"command resumes from them", file=sys.stderr)
    return 130


def _run_failure_code(exc: Exception) -> int:
    """Print a study run's expected failure as one line; its exit code.

    ValueError is a bad argument (trials, methods, true weights, seed, jobs, scheduler,
    --out in use): 2, as argparse.  TrialsFailed: 1; the finished trials are saved and a
    rerun retries the rest.
    """
    print(f"error: {exc}", file=sys.stderr)
    return 2 if isinstance(exc, ValueError) else 1


def cmd_study(args: argparse.Namespace) -> int:
    """``mfal study``: run (or resume) a registered study; 0 when every trial finished."""
    from .runner import TrialsFailed, get_study, run_study

    settings = {}
    if args.true_weights:
        settings["true_weights"] = args.true_weights
    for option, value in (("--methods", args.methods), ("--out", args.out)):
        if value is not None and not value.strip():
            print(f"error: {option}: empty; leave it out for the default", file=sys.stderr)
            return 2
    methods = None
    if args.methods:
        # "mf, exact" is "mf" and "exact"; "mf,,exact" or a trailing comma is a slip
        methods = [m.strip() for m in args.methods.split(",")]
        if not all(methods):
            print(f"error: --methods: an empty method name in {args.methods!r} (two commas "
                  f"in a row, or one at an end)", file=sys.stderr)
            return 2
    spec = get_study(args.name)
    out = args.out or f"results/{args.name}"
    t0 = time.perf_counter()
    try:
        summary = run_study(spec, methods=methods,
                            trials=args.trials if args.trials is not None
                            else spec.extra.get("trials", 50),
                            seed=args.seed, out=out, jobs=args.jobs, scheduler=args.scheduler,
                            settings=settings, progress=not args.quiet)
    except (ValueError, TrialsFailed) as exc:
        return _run_failure_code(exc)
    except KeyboardInterrupt:
        return _interrupted(out)
    print((Path(out) / "table.md").read_text() if (Path(out) / "table.md").exists()
          else json.dumps(summary["methods"], indent=1))
    print(f"summary: {Path(out) / 'summary.json'} ({time.perf_counter() - t0:.1f} s)")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``mfal reproduce``: the paper's studies and figures into one folder."""
    from .reproduce import reproduce
    from .runner import TrialsFailed

    try:
        report = reproduce(out=args.out, quick=args.quick, jobs=args.jobs, seed=args.seed,
                           scheduler=args.scheduler)
    except (ValueError, TrialsFailed) as exc:
        return _run_failure_code(exc)
    except KeyboardInterrupt:
        return _interrupted(f"{args.out}/<study>")
    print(f"report: {report}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``mfal`` argument parser: ``solve``, ``study``, ``learn`` and ``reproduce``."""
    p = argparse.ArgumentParser(prog="mfal", description=__doc__.replace("``", ""))
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("solve", help="solve one hitting (or LQR) OCP and print a summary")
    s.add_argument("plant", choices=PLANTS)
    s.add_argument("--weights", type=float, nargs="+",
                   help="cost weights in basis order, finite and >= 0 (default: "
                        f"{' '.join(map(str, HITTING_WEIGHTS))}; point mass: "
                        f"{' '.join(map(str, POINT_MASS_WEIGHTS))})")
    s.add_argument("--q0", type=float, default=0.0,
                   help="start, at rest: joint angle [deg] within ±90 (maccepa: its equilibrium "
                        "motor m1 too); point mass: position [m], target 0 (default: "
                        "%(default)s)")
    s.add_argument("--solver", default="ilqg", choices=("ilqg", "dms"),
                   help="(default: %(default)s)")
    s.add_argument("--dt", type=float, default=0.02,
                   help="control step [s] (default: %(default)s)")
    s.add_argument("--horizon", type=int, default=25,
                   help="control steps N (default: %(default)s)")
    s.add_argument("--plot", metavar="FILE.png",
                   help="save the trajectory and controls (default: no plot)")
    s.set_defaults(func=cmd_solve)

    s = sub.add_parser("study", help="run (or resume) a comparison study")
    s.add_argument("name", choices=("lqr", "wrist", "sensors"))
    s.add_argument("--methods", help="comma-separated method names (default: the study's)")
    s.add_argument("--trials", type=int,
                   help="trials per method (default: 50; sensors: 10)")
    s.add_argument("--seed", type=int, default=0, help="base seed of the trials (default: 0)")
    s.add_argument("--true-weights", type=float, nargs="+", dest="true_weights", metavar="W",
                   help="the expert's weights, scaled to sum to 1 (default: the study's)")
    s.add_argument("--jobs", type=int, help="local worker processes (default: core count)")
    s.add_argument("--scheduler", help="address of a Dask scheduler to run trials on")
    s.add_argument("--out", help="output folder (default: results/<study>)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_study)

    add_learn_parser(sub)

    s = sub.add_parser("reproduce", help="run every study and write DIR/report.md")
    s.add_argument("--quick", action="store_true", help="few trials (minutes, not an hour)")
    s.add_argument("--out", default="results", help="output folder (default: results)")
    s.add_argument("--jobs", type=int, help="local worker processes (default: core count)")
    s.add_argument("--seed", type=int, default=0, help="base seed of the trials (default: 0)")
    s.add_argument("--scheduler", help="address of a Dask scheduler to run trials on")
    s.set_defaults(func=cmd_reproduce)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``mfal`` command; returns the exit code."""
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
