"""Study settings: a study's defaults with a user's overrides merged in, checked by name.

Used by :func:`studies.runner.run_study` before anything is written, so that a misspelt key,
a NaN or a string where a number belongs is refused at once rather than in every trial.
"""

from __future__ import annotations

import inspect

import numpy as np

__all__ = ["check_mwal_options", "differences", "merge_settings"]


def merge_settings(defaults: dict, overrides: dict | None) -> dict:
    """A study's settings with ``overrides`` merged in, dict by dict.

    A nested dict is merged key by key (``{"model_free": {"ridge": 1e-3}}`` keeps the
    other ``model_free`` options), except where the override names another ``basis`` than
    the default's: its options belong to that basis, so it replaces the dict.  Top-level
    keys the study does not have are refused (a misspelt key would otherwise run the
    defaults), and so are non-finite numbers, which JSON would store as ``null``.
    """
    if overrides is None:
        overrides = {}
    if not isinstance(overrides, dict):
        raise ValueError(f"settings: expected a dict of overrides, got {overrides!r}")
    unknown = sorted(map(str, set(overrides) - set(defaults)))
    if unknown and defaults:
        raise ValueError(f"settings: unknown key(s) {unknown}; known: {sorted(defaults)}")
    # true_weights has its own check in run_study, which quotes the weights as given
    _check_finite_settings({k: v for k, v in overrides.items() if k != "true_weights"}, "")

    def merge(default, override, name):
        _check_kind(default, override, name)
        # a dict that leaves "basis" out tunes the default's basis (give "basis" to switch)
        if not (isinstance(default, dict) and isinstance(override, dict)) or (
                override.get("basis", default.get("basis")) != default.get("basis")):
            return override
        return {**default, **{k: merge(default.get(k), v, f"{name}.{k}")
                              for k, v in override.items()}}

    return {**defaults, **{k: merge(defaults.get(k), v, str(k)) for k, v in overrides.items()}}


def check_mwal_options(settings: dict, name: str = "", reserved: tuple = ()) -> None:
    """Refuse options :func:`mfal.mwal.mwal` does not take, in any dict keyed ``"mwal"``.

    A study passes such a dict on as keyword arguments: a misspelt option would fail
    every trial with a TypeError, after the trials that do not learn had run.
    ``reserved`` names options the caller passes itself (besides the truth and the
    callback).
    """
    from mfal.mwal import mwal

    known = {n for n, p in inspect.signature(mwal).parameters.items()
             if p.kind is p.KEYWORD_ONLY} - {"true_weights", "callback", *reserved}
    for key, value in settings.items():
        where = f"{name}.{key}" if name else str(key)
        if key == "mwal" and isinstance(value, dict):
            unknown = sorted(set(value) - known)
            if unknown:
                raise ValueError(f"{where}: unknown option(s) {unknown}; mwal() takes "
                                 f"{sorted(known)}")
        elif isinstance(value, dict):
            check_mwal_options(value, where, reserved)


def _check_kind(default, override, name: str) -> None:
    """Refuse a string where the default is a number or a list, and a non-dict where it is
    a dict: such an override fails inside every trial with numpy's message.  Numbers and
    lists stand for each other (a grid takes one count or one per dimension), and a bool
    may stand for a string (``second_order``: False or "rhs")."""
    numeric = (isinstance(default, (int, float, np.number, list, tuple, np.ndarray))
               and not isinstance(default, (bool, np.bool_)))
    if numeric and isinstance(override, (str, bytes)):
        want = "a list" if isinstance(default, (list, tuple, np.ndarray)) else "a number"
    elif isinstance(default, dict) and override is not None and not isinstance(override, dict):
        want = "a dict"
    else:
        return
    raise ValueError(f"{name}: expected {want} (the default is {default!r}), got "
                     f"{override!r}")


def _check_finite_settings(value, name: str) -> None:
    """Refuse NaN and inf anywhere in a settings override, naming the key."""
    if isinstance(value, dict):
        for k, v in value.items():
            _check_finite_settings(v, f"{name}.{k}" if name else str(k))
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _check_finite_settings(v, f"{name}[{i}]")
    elif isinstance(value, np.ndarray) and value.dtype.kind in "fc" and not np.all(
            np.isfinite(value)):
        raise ValueError(f"{name}: must be finite, got {value.tolist()}")
    elif isinstance(value, (float, np.floating)) and not np.isfinite(value):
        raise ValueError(f"{name}: must be finite, got {value}")


def differences(stored: dict, wanted: dict, limit: int = 3) -> str:
    """Where two study identities differ: ``"seed: 0 there, 5 here"``, at most ``limit``."""
    found = []

    def walk(a, b, name):
        if isinstance(a, dict) and isinstance(b, dict):
            for k in sorted(set(a) | set(b), key=str):
                walk(a.get(k, "(absent)"), b.get(k, "(absent)"), f"{name}{k}.")
        elif a != b:
            found.append(f"{name.rstrip('.')}: {a!r} there, {b!r} here")

    walk(stored, wanted, "")
    more = f"; and {len(found) - limit} more" if len(found) > limit else ""
    return "; ".join(found[:limit]) + more
