"""``summary.json``: every metric's mean, s.d., finite count and values over a study's trials."""

from __future__ import annotations

import warnings

import numpy as np

__all__ = ["summarise"]


def _jsonable(obj):
    """A JSON-ready copy: numpy values as Python ones, NaN and inf as ``None``."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    return obj


def _aggregate(values: list, name: str = "metric"):
    """Mean, s.d. and values of one metric over trials; a trial without it counts as NaN.

    ``count`` is the number of trials whose value is finite (every entry, for a vector,
    whose mean is taken entry by entry over the trials finite there): a trial that
    recorded NaN or inf (stored as ``null``) leaves the mean, and the tables say "k of n"
    (:func:`studies.records.coverage`) rather than average it away silently.
    """
    try:
        present = [np.asarray(v, dtype=float) for v in values if v is not None]
    except (TypeError, ValueError):  # ragged lists: no array
        present = None
    shapes = sorted({a.shape for a in present}) if present is not None else None
    if shapes is None or len(shapes) > 1:
        raise ValueError(f"{name}: the trials record values of different shapes "
                         f"({shapes or 'ragged'}); delete the odd trial files to run them again")
    shape = shapes[0] if shapes else ()
    arr = np.array([np.full(shape, np.nan) if v is None else np.asarray(v, dtype=float)
                    for v in values])
    count = int(np.isfinite(arr).reshape(len(arr), -1).all(axis=1).sum()) if len(arr) else 0
    if arr.ndim == 1:
        return {"mean": float(np.nanmean(arr)) if np.isfinite(arr).any() else None,
                "std": float(np.nanstd(arr)) if np.isfinite(arr).any() else None,
                "count": count, "values": values}
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a column without finite values: NaN
        return {"mean": np.nanmean(arr, axis=0).tolist(), "std": np.nanstd(arr, axis=0).tolist(),
                "count": count, "values": values}


def summarise(study_name: str, seed: int, trials: int, settings: dict,
              records: dict[str, list[dict]]) -> dict:
    """``summary.json``: per method, ``{"mean", "std", "values"}`` of every metric."""
    methods = {}
    for method, recs in records.items():
        recs = sorted(recs, key=lambda r: r["trial"])
        keys = sorted({k for r in recs for k in r["metrics"]})
        methods[method] = {k: _aggregate([r["metrics"].get(k) for r in recs],
                                         f"{method}: metric {k}") for k in keys}
    return _jsonable({"study": study_name, "seed": seed, "trials": trials,
                      "true_weights": settings.get("true_weights"), "settings": settings,
                      "methods": methods})
