"""The LQR study of Section III-C (Table I): point mass, cost (13), K = 7 demonstrations.

Setting: ``x = (q, qdot)``, ``qdot' = u / m`` with ``m = 0.02 kg`` (the paper
leaves ``m`` unstated; with 1 kg the features barely depend on ``w``, see
:func:`models.point_mass`; at 0.02 kg ``dv*/dw1 = (-1.78, 7.11)``), 50 Hz control,
``T = 0.04 s`` (2 steps), RK4, starts ``q0 in {-3, ..., 3}`` at rest.  The "incorrect
model" multiplies ``b`` by 0.8.  ``v*(w)`` of the truly optimal policy comes from the
finite-horizon discrete Riccati recursion on the true plant, and the value error of a method
is ``||v_k - v*(w_k)||`` averaged over its MWAL iterations ``k`` (Table I, row 1:
the quality of the learning signal).
"""

from __future__ import annotations

import functools
import json

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from mfal import feature_expectations
from mfal.bases import GraphLaplacian, Polynomial
from mfal.model_free import ModelFreeOracle
from mfal.model_based import ModelBasedOracle, expert_demonstrations
from mfal.mwal import Oracle, mwal
from mfal.product_basis import GaussianGrid, QuadraticInControls
from ocp import quadratic_basis

from .auxiliary import DESIGNS, auxiliary_transitions
from .figures import lqr_figures
from .plants import point_mass
from .records import capped_runs, coverage, mwal_record, trials_text
from .runner import Study

__all__ = ["STUDY", "SETTINGS", "riccati_values", "learn"]

SETTINGS = {
    # m = 0.02 (not 0.01): the Q function's velocity "walls" w1 qdot_T^2 scale as
    # 1/m^2 against the control cost, and at 0.01 they swamp the graph basis (weights
    # collapse to a vertex, error 1.13).  Still identifiable: dv*/dw1 = (-1.78, 7.11),
    # MB-incorrect error 0.047.  See benchmarks/results/lqr_laplacian.md.
    "mass": 0.02,
    "dt": 0.02,
    "horizon": 2,
    "true_weights": [0.8, 0.2],
    "starts": [[float(q), 0.0] for q in range(-3, 4)],
    "incorrect_input_scale": 0.8,
    "solver": "ilqg",
    "solver_options": {},
    # ranges ~ v*(w*) = (3.70, 0.59).  cycle_tol as in the wrist and sensor studies: a
    # Laplacian run that circles within 1e-3 stops (50 trials, L = 125: capped runs 23 / 18 /
    # 16 -> 11 / 8 / 8 at M = 300 / 600 / 900, the study 6 min 11 s -> 3 min 22 s, weight errors
    # equal to 4 digits); the exact methods converge by tol before any cycle
    "mwal": {"max_iterations": 300, "tol": 1e-9, "ranges": [3.7, 0.6], "cycle_tol": 1e-3},
    # auxiliary data: spread over this box, 1.15 x the extent of the optimal paths at w*
    # (|qdot| <= 5.8, |u| <= 5.8), keeping only transitions whose x_next stays in it
    # (outside, LSTDf extrapolates Q: the state feature 35x too large with the old box)
    "state_box": [[-3.5, -6.7], [3.5, 6.7]],
    "control_box": [[-6.7], [6.7]],
    "keep_next_in_box": True,
    # scrambled Halton batches instead of independent draws (50 trials, L = 125, M = 300-900:
    # weight error 0.023 / 0.012 / 0.009 against 0.031 / 0.015 / 0.016)
    "design": "halton",
    "poly_samples": 6,
    # graph scaled by a box 3x the sampling box: nodes beyond the data keep the fit
    # away from the eigenvectors' boundary behaviour (measured: state error -0.72 -> -0.13).
    # k = L - 1 (every node linked: a full Gaussian graph) and 100 eigenvectors: a unit
    # move of u_0 from its optimum changes Q_0 by 7e-4 of its range, below what the sparse
    # k = 30 graph's 20 vectors fit (weight error 0.27-0.38 at M = 300-900; now, 50 trials:
    # 0.031 / 0.015 / 0.016 at M = 300 / 600 / 900 with independent draws, 0.023 / 0.012 / 0.009
    # with the Halton design).  benchmarks/results/lqr_laplacian_density.md
    # L = 300 reference nodes (the paper's is 125): a denser graph, so the Nystrom extension
    # fits Q closer between nodes (50 trials: 0.023 / 0.012 / 0.009 -> 0.016 / 0.011 / 0.008,
    # value error 0.12 / 0.065 / 0.048 -> 0.075 / 0.049 / 0.039; M = 300 on seed 1 0.018 ->
    # 0.016; 20 trials at M = 300: L = 200 / 400 / 600 give 0.013 / 0.013 / 0.015 against
    # 0.011; the study 5 min 36 s against 3 min 22 s)
    # mf_plan_300: planning on LSTD's predicted paths (evaluation="plan") with the generic
    # Gaussian grid times (1, u, u^2), M = 300.  The plan needs only E[x' | x, u] in the
    # features' span, not Q: the grid's linear terms hold the point mass's linear step, so
    # with a small ridge the prediction is exact (20 trials, benchmarks/results/lqr_plan.md:
    # weight error 7e-6 at evaluation_ridge 1e-9, 1.9e-4 at 1e-7, 6.7e-3 at 1e-5); without
    # the linear terms (bumps only) 0.07 at ridge 1e-3, 0.18 at 1e-5
    "plan": {"samples": 300, "points": 6, "ridge": 1e-2, "evaluation_ridge": 1e-9},
    "laplacian": {"reference": 300, "n_eigenvectors": 100, "k": 299, "kernel_width": 0.5,
                  "constant": True, "scale_factor": 3.0, "candidates": 41, "refine": 1},
}

# Table I of the paper, x 1e-3: (value error, weight error) per column.
PAPER_TABLE = {"mb_correct": ("0", "4.33e-4"), "mb_incorrect": ("338.87", "53.02"),
               "mf_poly": ("0", "4.33e-4"), "mf_laplacian_300": ("45.27 ± 62.69", "10.29 ± 12.89"),
               "mf_laplacian_600": ("19.61 ± 28.35", "4.47 ± 6.22"),
               "mf_laplacian_900": ("18.84 ± 22.43", "3.62 ± 3.86")}


@functools.lru_cache(maxsize=4)
def _linear_model(mass: float, dt: float, input_scale: float = 1.0):
    plant = point_mass(mass, input_scale)
    x, u = plant.state, plant.control
    step = plant.discretize(dt)(x, u)
    jac = ca.Function("linearised_step", [x, u], [ca.jacobian(step, x), ca.jacobian(step, u)])
    A, B = (np.array(m) for m in jac(np.zeros(2), 0.0))
    return A, B


def riccati_values(weights: ArrayLike, settings: dict = SETTINGS) -> np.ndarray:
    """``v*(w)``: mean features of the Riccati-optimal policy from the study's starts."""
    A, B = _linear_model(settings["mass"], settings["dt"])
    dt, N = settings["dt"], settings["horizon"]
    w1, w2 = weights
    P, gains = w1 * np.eye(2), []
    for _ in range(N):
        K = np.linalg.solve(w2 * dt + B.T @ P @ B, B.T @ P @ A)
        P = A.T @ P @ (A - B @ K)
        gains.append(K)
    gains.reverse()
    values = []
    for x in np.array(settings["starts"]):
        control = 0.0
        for K in gains:
            u = -K @ x
            control += float(u @ u) * dt
            x = A @ x + B @ u
        values.append([float(x @ x), control])
    return np.mean(values, axis=0)


@functools.lru_cache(maxsize=4)
def _demonstrations(settings_json: str):
    s = json.loads(settings_json)
    basis = quadratic_basis()
    demos = expert_demonstrations(point_mass(s["mass"]), basis, s["true_weights"], s["starts"],
                                  s["dt"], s["horizon"], solver=s["solver"],
                                  **s.get("solver_options", {}).get(s["solver"], {}))
    return demos, feature_expectations(demos, basis)


def learn(settings: dict, oracle: Oracle) -> dict:
    """Run MWAL with ``oracle`` against the study's demonstrations; Table I's metrics."""
    _, ve = _demonstrations(json.dumps(settings, sort_keys=True))
    opts = dict(settings["mwal"])
    ranges = opts.pop("ranges")
    result = mwal(oracle, ve, ranges=ranges, true_weights=settings["true_weights"], **opts)
    W, V = result.history["weights"], result.history["values"]
    truth = np.array([riccati_values(w, settings) for w in W]).reshape(V.shape)
    metrics, curves = mwal_record(result, settings["true_weights"])
    metrics["value_error"] = (float(np.mean(np.linalg.norm(V - truth, axis=1))) if len(V)
                              else None)
    return {"metrics": metrics, "curves": curves}


def _model_based(settings: dict, input_scale: float) -> dict:
    demos, _ = _demonstrations(json.dumps(settings, sort_keys=True))
    model = point_mass(settings["mass"], input_scale)
    oracle = ModelBasedOracle(model, quadratic_basis(), demos.start_states, settings["dt"],
                              settings["horizon"], solver=settings["solver"],
                              **settings.get("solver_options", {}).get(settings["solver"], {}))
    out = learn(settings, oracle)
    # solves that did not converge: MWAL then used their last iterates (as the wrist study)
    out["metrics"]["solver_failures"] = float(oracle.failures)
    return out


def mb_correct(settings: dict, rng: np.random.Generator) -> dict:
    """Model-based MWAL with the true point mass."""
    return _model_based(settings, 1.0)


def mb_incorrect(settings: dict, rng: np.random.Generator) -> dict:
    """Model-based MWAL with ``b`` scaled by ``incorrect_input_scale``."""
    return _model_based(settings, settings["incorrect_input_scale"])


def _auxiliary(settings: dict, samples: int, rng: np.random.Generator):
    return auxiliary_transitions(point_mass(settings["mass"]), settings["dt"], samples, rng,
                                 state_box=settings["state_box"],
                                 control_box=settings["control_box"], design=settings["design"],
                                 keep_next_in_box=settings.get("keep_next_in_box", False))


def check_settings(settings: dict) -> None:
    """Refuse an unknown auxiliary design, or ``plan`` options mf_plan_300 does not take,
    before any trial runs."""
    if settings.get("design") not in DESIGNS:
        raise ValueError(f"design: must be one of {', '.join(DESIGNS)}, "
                         f"got {settings.get('design')!r}")
    plan = settings.get("plan")
    if not isinstance(plan, dict):
        raise ValueError(f"plan: expected a dict of mf_plan_300's options, got {plan!r}")
    # samples and points come from the defaults: overrides merge into them
    unknown = sorted(plan.keys() - set(PLAN_KEYS))
    if unknown:
        raise ValueError(f"plan: unknown {', '.join(unknown)} (its keys: {', '.join(PLAN_KEYS)})")


def _z_box(settings: dict, factor: float = 1.0):
    """Box of ``z = (x, u)``: the sampling box, scaled by ``factor`` about its centre."""
    (xlo, xhi), (ulo, uhi) = settings["state_box"], settings["control_box"]
    lo, hi = np.array([*xlo, *ulo], float), np.array([*xhi, *uhi], float)
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * factor
    return list(mid - half), list(mid + half)


def mf_poly(settings: dict, rng: np.random.Generator) -> dict:
    """Model-free MWAL, the paper's six monomials, ``M = 6`` random transitions."""
    demos, _ = _demonstrations(json.dumps(settings, sort_keys=True))
    data = _auxiliary(settings, settings["poly_samples"], rng)
    oracle = ModelFreeOracle(data, quadratic_basis(), Polynomial.paper_lqr(scale=_z_box(settings)),
                             demos.start_states, settings["horizon"], (-np.inf, np.inf))
    return learn(settings, oracle)


def _mf_laplacian(samples: int):
    def method(settings: dict, rng: np.random.Generator) -> dict:
        demos, _ = _demonstrations(json.dumps(settings, sort_keys=True))
        data = _auxiliary(settings, samples, rng)
        opts = dict(settings["laplacian"])
        greedy = {k: opts.pop(k) for k in ("candidates", "refine")}
        scale = _z_box(settings, opts.pop("scale_factor", 1.0))
        basis = GraphLaplacian(opts.pop("n_eigenvectors"), rng=rng, scale=scale, **opts)
        oracle = ModelFreeOracle(data, quadratic_basis(), basis, demos.start_states,
                                 settings["horizon"], settings["control_box"], **greedy)
        return learn(settings, oracle)
    method.__doc__ = (f"Model-free MWAL, graph Laplacian (L reference samples redrawn per "
                      f"trial), M = {samples}.")
    return method


# mf_plan_300's options: the grid's, then ModelFreeOracle's
PLAN_KEYS = ("samples", "points", "width", "linear", "ridge", "evaluation_ridge",
             "plan_warm_iterations", "plan_leverage_weight")


def mf_plan_300(settings: dict, rng: np.random.Generator) -> dict:
    """Model-free MWAL planning on LSTD's predicted paths: a Gaussian grid over the state box
    times ``(1, u, u^2)``, ``M = plan["samples"]`` (300) transitions (beyond the paper)."""
    demos, _ = _demonstrations(json.dumps(settings, sort_keys=True))
    opts = dict(settings["plan"])
    data = _auxiliary(settings, opts.pop("samples"), rng)
    state = GaussianGrid(settings["state_box"], opts.pop("points"), opts.pop("width", 1.0),
                         linear=opts.pop("linear", True))
    basis = QuadraticInControls(state, data.nu, control_scale=settings["control_box"])
    oracle = ModelFreeOracle(data, quadratic_basis(), basis, demos.start_states,
                             settings["horizon"], settings["control_box"], evaluation="plan",
                             **opts)
    out = learn(settings, oracle)
    out["metrics"].update(plan_failures=float(oracle.plan_failures),
                          plan_budget_stops=float(oracle.plan_budget_stops))
    return out


def _cell(entry: dict | None, key: str) -> str:
    if not entry or key not in entry or entry[key]["mean"] is None:
        return "-"
    m, s = 1e3 * entry[key]["mean"], 1e3 * entry[key]["std"]
    cell = f"{m:.3g} ± {s:.2g}" if s > 1e-3 * abs(m) + 1e-12 else f"{m:.3g}"
    return cell + coverage(entry, key)


def table(summary: dict) -> str:
    """Table I layout (values x 1e-3), ours beside the paper's."""
    methods = summary["methods"]
    lines = [f"# LQR study (Table I), {trials_text(summary['trials'])}, seed {summary['seed']}, "
             f"true weights {summary['true_weights']}", "",
             "Values are (mean ± s.d. over trials, population s.d.) x 1e-3; the paper's "
             "beside them; model-based methods are one seed-independent run.", "",
             "| method | ‖v̂ − v*‖ | paper | ‖ŵ − w*‖ | paper | iterations | runs at the "
             "iteration cap |",
             "|---|---|---|---|---|---|---|"]
    for name, entry in methods.items():
        pv, pw = PAPER_TABLE.get(name, ("", ""))
        it = entry.get("iterations", {}).get("mean")
        lines.append(f"| {name} | {_cell(entry, 'value_error')} | {pv} | "
                     f"{_cell(entry, 'weight_error')} | {pw} | {it:.0f} | "
                     f"{capped_runs(entry)} |")
    lines += ["", "A run at the iteration cap counts with its last iterate, not a fixed point."]
    failed = {name: entry["solver_failures"]["mean"] for name, entry in methods.items()
              if (entry.get("solver_failures", {}).get("mean") or 0) > 0}
    if failed:
        lines.append("Solves that did not converge (MWAL used their last iterates): " + ", ".join(
            f"{name} {n:.0f}" for name, n in failed.items()) + ".")
    return "\n".join(lines) + "\n"


STUDY = Study(
    name="lqr",
    settings=SETTINGS,
    methods={"mb_correct": mb_correct, "mb_incorrect": mb_incorrect, "mf_poly": mf_poly,
             **{f"mf_laplacian_{M}": _mf_laplacian(M) for M in (300, 600, 900)},
             "mf_plan_300": mf_plan_300},
    default_methods=("mb_correct", "mb_incorrect", "mf_poly", "mf_laplacian_300",
                     "mf_laplacian_600", "mf_laplacian_900", "mf_plan_300"),
    table=table,
    seed_independent=("mb_correct", "mb_incorrect"),
    check=check_settings,
    figures=lqr_figures,
)
