"""What a study trial records of an MWAL run, and the run counts the tables show."""

from __future__ import annotations

import json
from numbers import Real
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:  # annotations only: the runner does not load mfal
    from mfal.mwal import MWALResult

__all__ = ["mwal_record", "edge_runs", "capped_runs", "coverage", "read_record", "read_trial",
           "trials_text"]

TRIAL_KEYS = ("method", "trial", "seed", "metrics", "curves")


def _remedy(path: Path) -> str:
    return ("delete it to run that trial again" if path.name != "study.json"
            else "choose another --out, or restore it")


def read_record(path: Path, keys: tuple[str, ...]) -> dict:
    """A saved JSON object with ``keys``, or a ValueError naming the file and the remedy."""
    try:
        record = json.loads(path.read_text())
    except (ValueError, TypeError) as err:  # truncated or edited by hand
        problem = f"unreadable JSON: {err}"
    else:
        missing = [k for k in keys if k not in record] if isinstance(record, dict) else None
        problem = (f"a JSON {type(record).__name__}, not an object" if missing is None
                   else f"missing {', '.join(missing)}" if missing else None)
    if problem:
        raise ValueError(f"{path}: not a valid record ({problem}); {_remedy(path)}")
    return record


def _numeric(value, objects: bool) -> bool:
    """A number, null, or lists (and, with ``objects``, JSON objects) of them."""
    if value is None or isinstance(value, Real):
        return True
    if isinstance(value, list):
        return all(_numeric(v, objects) for v in value)
    if objects and isinstance(value, dict):  # curves may group arrays (a plan's q, qdot, ...)
        return all(_numeric(v, objects) for v in value.values())
    return False


def read_trial(path: Path, method: str, trial: int, seed: int | None) -> dict:
    """A saved trial record that belongs where it lies, or a ValueError naming the file.

    It must record ``method`` and ``trial`` (its folder and file name: a copied file is
    no new trial) and, unless ``seed`` is None (a seed-independent method), the trial seed
    of this study; its metrics must hold numbers or arrays of them, its curves too.
    """
    rec = read_record(path, TRIAL_KEYS)
    problem = None
    if rec["method"] != method:
        problem = f"it records method {rec['method']!r}, not {method!r} (a moved file?)"
    elif type(rec["trial"]) is not int or rec["trial"] != trial:
        problem = f"it records trial {rec['trial']!r}, not {trial} (a copied file?)"
    elif seed is not None and rec["seed"] != seed:
        problem = (f"it was run with trial seed {rec['seed']!r}, not this study's {seed} "
                   f"(a trial of another --seed?)")
    else:
        for part in ("metrics", "curves"):
            if not isinstance(rec[part], dict):
                problem = f"{part}: not a JSON object"
                break
            bad = next((k for k, v in rec[part].items()
                        if not _numeric(v, objects=part == "curves")), None)
            if bad is not None:
                problem = f"{part}: {bad} is {rec[part][bad]!r:.60}, not numbers"
                break
    if problem:
        raise ValueError(f"{path}: not a valid trial record ({problem}); {_remedy(path)}")
    return rec


def mwal_record(result: MWALResult, true_weights: ArrayLike) -> tuple[dict, dict]:
    """A trial's metrics and learning curves from one :class:`mfal.mwal.MWALResult`.

    ``result`` must come from a run given ``true_weights`` (for its weight-error curve).
    """
    metrics = {"weights": result.weights,
               "weight_error": float(np.linalg.norm(result.weights - np.asarray(true_weights))),
               "iterations": result.iterations, "converged": float(result.converged),
               "oracle_failed": float(result.status == "oracle_failed"),
               "on_boundary": float(result.on_boundary)}
    # the history is valued before each update; its last point is the estimate returned
    curves = {"J_MWAL": result.history["J_MWAL"],
              "weight_error": np.append(result.history["weight_error"], metrics["weight_error"])}
    return metrics, curves


def edge_runs(entry: dict) -> str:
    """How many of a method's MWAL runs ended on the simplex's edge.

    Parameters
    ----------
    entry : dict
        The method's entry of ``summary.json`` (``{metric: {"mean", "std", "values"}}``).

    Returns
    -------
    str
        ``"k / n"``: ``k`` of the ``n`` runs that recorded ``on_boundary`` had a weight
        below ``mfal.mwal.BOUNDARY``; ``"-"`` when none recorded it (a method without
        MWAL, or trials written before the metric existed).
    """
    return _runs(entry, "on_boundary", bool)


def capped_runs(entry: dict) -> str:
    """How many of a method's MWAL runs stopped at the iteration cap, not converged.

    ``"k / n"`` over the runs that recorded ``converged``; ``"-"`` for a method without
    MWAL.  Such a run's weights are its last iterate, not a fixed point.
    """
    return _runs(entry, "converged", lambda v: not v)


def _runs(entry: dict, metric: str, counts: Callable[[float], bool]) -> str:
    """``"k / n"``: ``k`` of the ``n`` runs that recorded ``metric`` count; ``"-"`` for none."""
    values = [v for v in entry.get(metric, {}).get("values", []) if v is not None]
    return f"{sum(1 for v in values if counts(v))} / {len(values)}" if values else "-"


def coverage(entry: dict, key: str) -> str:
    """``" (k of n trials)"`` when only ``k`` of a metric's ``n`` trials gave a finite value
    (the others recorded NaN, inf or nothing, and are not in its mean); ``""`` otherwise."""
    metric = entry.get(key, {})
    n = len(metric.get("values", []))
    k = metric.get("count", sum(v is not None for v in metric.get("values", [])))
    return f" ({k} of {n} trials)" if k < n else ""


def trials_text(n: int) -> str:
    """``"1 trial"``, ``"50 trials"``: a table heading's count."""
    return f"{n} trial" + ("" if n == 1 else "s")
