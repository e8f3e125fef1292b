"""Fig. 3(a)'s table for the wrist study: ours beside the paper's, behaviour on both plants,
and the model-free oracles' value check at ``w*``."""

from __future__ import annotations

from mfal.mwal import BOUNDARY

from .records import capped_runs, coverage, edge_runs, trials_text

__all__ = ["PAPER", "table"]

PAPER = {"weight_error": {"mb_correct": "0.002", "mb_incorrect": "0.452",
                          "mf": "0.033 ± 0.021", "exact": "-"},
         "cost_human": {"exact": "-0.343", "mb_correct": "-", "mb_incorrect": "0.367",
                        "mf": "-0.322 ± 0.028"},
         "cost_maccepa": {"exact": "-0.030", "mb_correct": "-", "mb_incorrect": "0.286",
                          "mf": "-0.030 ± 0.000"}}


def _fmt(entry: dict, key: str, digits: int = 3, counted: bool = True) -> str:
    """``mean ± s.d.``, with "(k of n trials)" when some trials gave no finite value
    (``counted=False`` where the caller says so itself)."""
    if key not in entry or entry[key]["mean"] is None:
        return "-"
    m, s = entry[key]["mean"], entry[key]["std"]
    return f"{m:.{digits}f} ± {s:.{digits}f}" + (coverage(entry, key) if counted else "")


def _mf_basis_note(summary: dict) -> str:
    """Which value basis ``mf`` learned with, since the paper's bracket is its Laplacian's."""
    basis = summary.get("settings", {}).get("model_free", {}).get("basis", "laplacian")
    if basis == "laplacian":
        return "mf uses the paper's graph-Laplacian value basis."
    note = (f"mf uses the study's `{basis}` value basis (a Gaussian state grid times "
            f"(1, u, u u^T), with an exact box QP for the greedy step), not the paper's graph "
            f"Laplacian, which is mf_laplacian here; the bracket beside mf is the paper's "
            f"Laplacian result.")
    if "mf_plan" in summary.get("methods", {}):
        note += (" mf_plan learns from the same data and basis, with open-loop controls planned "
                 "on LSTD's predicted paths in place of the greedy policy (beyond the paper).")
    return note


def _estimate_note(entry: dict) -> str:
    """The model-free estimate of LSTDf's error, with its count if it covers fewer trials."""
    if "lstd_minus_path" not in entry:
        return ""
    values = entry["lstd_minus_path"].get("values", [])  # None where a trial lacks it
    n = sum(v is not None for v in values)
    counted = f" (over {n} of {len(values)} trials)" if n < len(values) else ""
    mean = ", ".join(f"{v:+.3f}" for v in entry["lstd_minus_path"]["mean"])
    return f"; LSTDf − predicted path, from the data alone{counted} ({mean})"


def _oracle_lines(methods: dict, order: list) -> list[str]:
    """The model-free oracles' error at ``w*`` and its two parts (``oracle_check``)."""
    def vec(entry, key):
        return "(" + ", ".join(f"{v:+.3f}" for v in entry[key]["mean"]) + ")"

    rows = []
    for m in order:
        entry = methods[m]
        values = entry.get("value_error_true_weights", {}).get("values", [])
        flags = entry.get("oracle_check_failed", {}).get("values", [])
        failed, n = sum(v == 1.0 for v in flags), sum(v is not None for v in values)
        if n:
            # failed checks, or a study resumed from trials run before them
            notes = [f"{failed} of {len(values)} trials' rollouts diverged"] if failed else []
            if len(values) - n - failed > 0:
                notes.append(f"{len(values) - n - failed} ran before the check")
            counted = f" (over {n} of {len(values)} trials: {'; '.join(notes)})" if notes else ""
            error = _fmt(entry, 'value_error_true_weights', counted=False)
            rows.append(f"- {m}: {error}{counted}; "
                        f"signed means v(w*) − expert {vec(entry, 'value_error_features')} = "
                        f"{'plan' if m == 'mf_plan' else 'LSTDf'} − rollout "
                        f"{vec(entry, 'evaluation_error')} + rollout − expert "
                        f"{vec(entry, 'policy_gap')}"
                        + _estimate_note(entry))
        elif failed:
            rows.append(f"- {m}: no value: {failed} of {len(flags)} trials' rollouts on the "
                        f"true wrist diverged")
    if not rows:
        return []
    return ["", "The oracle's value error at w* (issue 6: |v(w*) − expert| / range, the mean "
                "over accuracy, velocity and effort), after learning; the rollout is the "
                "oracle's greedy policy for w* on the true wrist (mf_plan: its planned controls, "
                "open-loop):", ""] + rows


def table(summary: dict) -> str:
    """Fig. 3(a)'s table, ours beside the paper's, plus behaviour on both plants."""
    methods = summary["methods"]
    order = [m for m in ("exact", "mb_correct", "mb_incorrect", "mf", "mf_plan", "mf_laplacian")
             if m in methods]
    order += [m for m in methods if m not in order]
    head = "| | " + " | ".join(order) + " |"
    rule = "|---|" + "---|" * len(order)
    lines = [f"# Wrist study (Fig. 3a), {trials_text(summary['trials'])}, seed {summary['seed']}, "
             f"true weights {summary['true_weights']}", "",
             "Mean ± s.d. over trials (population s.d.; exact, mb_correct and mb_incorrect "
             "use no random data and run once); the paper's value in brackets (its task "
             "scaling differs).", "", _mf_basis_note(summary),
             "", head, rule]
    rows = [("weight error ‖ŵ − w*‖", "weight_error"), ("cost, human", "cost_human"),
            ("cost, MACCEPA", "cost_maccepa")]
    for label, key in rows:
        cells = [f"{_fmt(methods[m], key)} [{PAPER.get(key, {}).get(m, '-')}]" for m in order]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    for plant in ("human", "maccepa"):
        for label, key, d in (("hit error [deg]", "hit_error", 2),
                              ("impact velocity [rad/s]", "impact_velocity", 2),
                              ("effort", "effort", 3)):
            cells = [_fmt(methods[m], f"{key}_{plant}", d) for m in order]
            lines.append(f"| {label}, {plant} | " + " | ".join(cells) + " |")
    weights = [f"{m}: ({', '.join(f'{v:.3f}' for v in methods[m]['weights']['mean'])})"
               for m in order]
    lines += ["", "Learnt weights (mean): " + "; ".join(weights)]
    runs = {m: edge_runs(methods[m]) for m in order}
    edges = [f"{m} {e}" for m, e in runs.items() if e != "-"]
    if edges:
        lines += ["", f"MWAL runs that ended on the simplex's edge (a weight below {BOUNDARY:g}, "
                      "as when no weight makes the learner's policy match the expert in every "
                      "feature): " + ", ".join(edges)]
    lines += _oracle_lines(methods, order)
    capped = [f"{m} {c}" for m in order if (c := capped_runs(methods[m])) != "-"]
    if capped:
        lines += ["", "MWAL runs stopped at the iteration cap, not converged (their weights "
                      "are the last iterate): " + ", ".join(capped)]
    return "\n".join(lines) + "\n"
