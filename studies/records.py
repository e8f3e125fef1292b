"""What a study trial records of an MWAL run, and the run counts the tables show."""

from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["mwal_record", "edge_runs", "capped_runs"]


def mwal_record(result, true_weights) -> tuple[dict, dict]:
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
