"""Recording files of the paper's experiment (Section IV-B): one trial per file.

A trial holds the joint angle (the paper: a Flock of Birds sensor at 500 Hz) and any
number of surface-EMG channels, sampled on one regular clock.  Two encodings:

* CSV: leading ``# key=value`` comment lines (metadata), one header row naming the
  columns ``time``, ``angle`` and the EMG channels, then one row per sample.
* ``.npz`` (read with ``allow_pickle=False``): arrays ``time`` (n,), ``angle`` (n,),
  ``emg`` (n, c), ``channels`` (c,) strings, and metadata as 0-d arrays.

Metadata: ``sample_rate`` [Hz] and ``kind`` (``demonstration`` or ``babbling``) are
required; ``start_label`` is required for demonstrations; ``angle_unit`` is ``rad``
(default) or ``deg``.  Other keys are kept as strings.  The format is described for
users in ``docs/recordings.md``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .recording_formats import (_ARRAYS, _from_columns, _metadata, _read_csv, _read_npz,
                                _reserved_variant)

__all__ = ["KINDS", "Recording", "label_key", "load_recording", "load_recordings",
           "save_recording", "select_recordings"]

KINDS = ("demonstration", "babbling")
# Largest tolerated deviation of one sampling interval from 1 / sample_rate (relative).
_TIME_TOLERANCE = 0.01


@dataclass(frozen=True, eq=False)
class Recording:
    """One recorded trial on a regular clock.

    Parameters
    ----------
    time : array (n,)
        Sample times [s], strictly increasing with period ``1 / sample_rate``.
    angle : array (n,)
        Joint angle [rad].
    emg : array (n, c)
        EMG channels, columns named by ``channels``.
    channels : tuple of str
    sample_rate : float
        [Hz].
    kind : {"demonstration", "babbling"}
    start_label : str
        Groups the trials of one start position (demonstrations); may be empty for babbling.
        Stored stripped of surrounding whitespace; labels equal as numbers (``-20``,
        ``-20.0``) are one start position (:func:`label_key`).
    source : str
        Where the trial came from (a file path), used in error messages.
    metadata : dict of str -> str
        Any further ``key=value`` entries of the file.
    """

    time: np.ndarray
    angle: np.ndarray
    emg: np.ndarray
    channels: tuple
    sample_rate: float
    kind: str
    start_label: str = ""
    source: str = "<memory>"
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        where = self.source
        t = _finite(where, "time", self.time, 1)
        angle = _finite(where, "angle", self.angle, 1)
        emg = _finite(where, "emg", self.emg, 2)
        channels = tuple(str(c) for c in self.channels)
        if emg.shape[1] != len(channels):
            raise ValueError(f"{where}: emg has {emg.shape[1]} column(s) but channels names "
                             f"{len(channels)}: {list(channels)}")
        if len(set(channels)) != len(channels):
            raise ValueError(f"{where}: channels: duplicate names in {list(channels)}")
        odd = [c for c in channels if c in ("time", "angle") or not c.strip()]
        if odd:  # the columns of a file could not tell them apart
            raise ValueError(f"{where}: channels: names {odd} are not usable (the time and "
                             f"angle columns have those names; a name must not be empty)")
        if not (t.size == angle.size == emg.shape[0]):
            raise ValueError(f"{where}: time ({t.size}), angle ({angle.size}) and emg "
                             f"({emg.shape[0]}) must have the same number of samples")
        if t.size < 2:
            raise ValueError(f"{where}: time: need at least 2 samples, got {t.size}")
        if self.kind not in KINDS:
            raise ValueError(f"{where}: kind: must be one of {KINDS}, got {self.kind!r}")
        label = str(self.start_label).strip()  # CSV metadata is stripped; .npz and memory too
        if self.kind == "demonstration" and not label:
            raise ValueError(f"{where}: start_label: required for a demonstration")
        rate = float(self.sample_rate)
        if not (np.isfinite(rate) and rate > 0):
            raise ValueError(f"{where}: sample_rate: must be positive and finite, got {rate}")
        _check_clock(where, t, rate)
        clash = sorted(k for k in map(str, self.metadata) if _reserved_variant(k))
        if clash:  # in a file they would override the trial's own fields, or look misspelt
            raise ValueError(f"{where}: metadata: keys {clash} are (variants of) the reserved "
                             f"{sorted({_reserved_variant(k) for k in clash})}; pass those as "
                             f"arguments or rename the keys")
        set_ = object.__setattr__
        for name, value in (("time", t), ("angle", angle), ("emg", emg), ("channels", channels),
                            ("sample_rate", rate), ("start_label", label),
                            ("metadata", {str(k): str(v) for k, v in self.metadata.items()})):
            set_(self, name, value)

    n_samples = property(lambda self: self.time.size)
    duration = property(lambda self: float(self.time[-1] - self.time[0]))

    def select(self, channels: Sequence[str] | None) -> Recording:
        """The same trial with only ``channels`` (in that order), or all when ``None``."""
        if channels is None:
            return self
        if isinstance(channels, str):  # tuple("u1") would be ("u", "1")
            raise ValueError(f"channels: expected a list of channel names, got the string "
                             f"{channels!r} (give [{channels!r}])")
        channels = tuple(channels)
        if not all(isinstance(c, str) for c in channels):
            raise ValueError(f"channels: expected channel names (strings), got {list(channels)}")
        missing = [c for c in channels if c not in self.channels]
        if missing:
            raise ValueError(f"{self.source}: channels: missing {missing}; "
                             f"the file has {list(self.channels)}")
        cols = [self.channels.index(c) for c in channels]
        return Recording(self.time, self.angle, self.emg[:, cols], channels, self.sample_rate,
                         self.kind, self.start_label, self.source, self.metadata)


def label_key(label: object) -> float | str:
    """What identifies a start position: its number if the (stripped) label is a finite
    number, so ``"-20"``, ``"-20.0"`` and ``" -20 "`` are one start, else its stripped text."""
    text = str(label).strip()
    try:
        value = float(text)
    except ValueError:
        return text
    return value if np.isfinite(value) else text


def _finite(where: str, name: str, value, ndim: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if ndim == 2 and arr.ndim == 1 and arr.size == 0:
        arr = arr.reshape(0, 0)
    if arr.ndim != ndim:
        raise ValueError(f"{where}: {name}: expected a {ndim}-D array, got shape {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        raise ValueError(f"{where}: {name}: {int(bad.sum())} NaN or inf value(s), "
                         f"first at sample {row}")
    return arr


def _check_clock(where: str, t: np.ndarray, rate: float) -> None:
    step = np.diff(t)
    if np.any(step <= 0):
        i = int(np.argmax(step <= 0))
        raise ValueError(f"{where}: time: not strictly increasing at sample {i + 1} "
                         f"({t[i]:.6g} s -> {t[i + 1]:.6g} s)")
    period = 1.0 / rate
    deviation = np.abs(step - period) / period
    if np.any(deviation > _TIME_TOLERANCE):
        i = int(np.argmax(deviation))
        median_rate = 1.0 / float(np.median(step))
        if abs(median_rate - rate) / rate > _TIME_TOLERANCE:
            raise ValueError(f"{where}: sample_rate: declared {rate:g} Hz but the time column "
                             f"runs at {median_rate:.6g} Hz")
        raise ValueError(f"{where}: time: irregular sampling, interval {step[i]:.6g} s at "
                         f"sample {i + 1} (expected {period:.6g} s)")


def load_recording(path: str | Path, channels: Sequence[str] | None = None,
                   expected_rate: float | None = None,
                   min_duration: float | None = None) -> Recording:
    """Read and validate one trial (``.csv`` or ``.npz``).

    Parameters
    ----------
    path : str or Path
    channels : sequence of str, optional
        EMG channels to keep, in this order; a missing one is an error.  Default: all.
    expected_rate : float, optional
        Required sample rate [Hz]; a file declaring another is an error.
    min_duration : float, optional
        Shortest acceptable trial [s] (e.g. the task duration plus filter margins).

    Raises
    ------
    ValueError
        Naming the file and the field: missing metadata or columns, NaN/inf, non-monotonic
        or irregular time, a wrong sample rate, missing channels, a too short trial.
    """
    path = Path(path)
    _check_arguments(expected_rate, min_duration)
    if not path.is_file():
        raise ValueError(f"{path}: path: no such file")
    if path.suffix == ".npz":
        cols = _read_npz(path)
    elif path.suffix == ".csv":
        cols = _from_columns(str(path), *_read_csv(path))
    else:
        raise ValueError(f"{path}: path: unknown extension {path.suffix!r} (use .csv or .npz)")
    meta = _metadata(str(path), cols["meta"])
    angle = np.asarray(cols["angle"], dtype=float)
    if meta["unit"] == "deg":
        angle = np.deg2rad(angle)
    rec = Recording(cols["time"], angle, cols["emg"], tuple(cols["channels"]),
                    meta["sample_rate"], meta["kind"], meta["start_label"], str(path),
                    meta["metadata"])
    return _checked(rec, channels, expected_rate, min_duration)


def _check_arguments(expected_rate, min_duration) -> None:
    for name, value in (("expected_rate", expected_rate), ("min_duration", min_duration)):
        if value is not None and (isinstance(value, (bool, np.bool_))
                                  or not isinstance(value, (int, float, np.integer, np.floating))):
            raise ValueError(f"{name}: must be a number [{'Hz' if name[0] == 'e' else 's'}], "
                             f"got {value!r}")
    if expected_rate is not None and not (np.isfinite(expected_rate) and expected_rate > 0):
        raise ValueError(f"expected_rate: must be positive and finite, got {expected_rate}")
    if min_duration is not None and not (np.isfinite(min_duration) and min_duration >= 0):
        raise ValueError(f"min_duration: must be non-negative and finite, got {min_duration}")


def _checked(rec: Recording, channels, expected_rate, min_duration) -> Recording:
    path = rec.source
    if expected_rate is not None and abs(rec.sample_rate - expected_rate) > 1e-9 * expected_rate:
        raise ValueError(f"{path}: sample_rate: {rec.sample_rate:g} Hz, expected "
                         f"{expected_rate:g} Hz")
    if min_duration is not None and rec.duration < min_duration:
        raise ValueError(f"{path}: time: trial lasts {rec.duration:.4g} s, shorter than the "
                         f"required {min_duration:.4g} s")
    return rec.select(channels)


def save_recording(recording: Recording, path: str | Path) -> Path:
    """Write ``recording`` as ``.csv`` or ``.npz`` (chosen by the suffix); returns the path."""
    path = Path(path)
    meta = {"sample_rate": repr(recording.sample_rate), "kind": recording.kind,
            "start_label": recording.start_label, "angle_unit": "rad", **recording.metadata}
    if path.suffix == ".npz":
        clash = sorted(set(recording.metadata) & set(_ARRAYS))
        if clash:
            raise ValueError(f"{path}: metadata: keys {clash} are the .npz array names; "
                             f"rename them or write .csv")
        np.savez(path, time=recording.time, angle=recording.angle, emg=recording.emg,
                 channels=np.array(recording.channels, dtype=str),
                 **{k: np.array(str(v)) for k, v in meta.items()})
    elif path.suffix == ".csv":
        for key, value in meta.items():
            if any(ch in str(key) + str(value) for ch in "\n\r") or "=" in str(key):
                raise ValueError(f"metadata: key {key!r} or its value cannot be written to CSV")
        odd = [c for c in recording.channels
               if c != c.strip() or any(ch in c for ch in ',"\n\r')]
        if odd:  # the header would split or strip them
            raise ValueError(f"{path}: channels: names {odd} cannot be written to CSV (commas, "
                             f"quotes, line breaks or surrounding spaces); write .npz")
        data = np.column_stack([recording.time, recording.angle, recording.emg])
        head = "".join(f"# {k}={v}\n" for k, v in meta.items())
        head += ",".join(("time", "angle") + recording.channels) + "\n"
        with open(path, "w", encoding="utf-8") as fh:  # what the reader decodes
            fh.write(head)
            # 17 digits: float64 round-trips exactly (absolute clocks such as 1.7e9 s too)
            np.savetxt(fh, data, delimiter=",", fmt="%.17g")
    else:
        raise ValueError(f"{path}: path: unknown extension {path.suffix!r} (use .csv or .npz)")
    return path


def load_recordings(source: str | Path | Iterable[str | Path],
                    channels: Sequence[str] | None = None,
                    expected_rate: float | None = None, kind: str | None = None,
                    min_duration: float | None = None) -> list[Recording]:
    """Load every trial of a directory (``*.csv``, ``*.npz``, sorted by name) or of a list of paths.

    ``kind`` keeps only demonstrations or only babbling; the other arguments are those
    of :func:`load_recording`, applied to every file of that kind (every file is still
    read and validated as a recording).
    """
    if isinstance(source, (str, Path)) and Path(source).is_dir():
        paths = sorted(p for p in Path(source).iterdir() if p.suffix in (".csv", ".npz"))
        if not paths:
            raise ValueError(f"{source}: directory holds no .csv or .npz recordings")
    elif isinstance(source, (str, Path)):
        paths = [Path(source)]
    else:
        paths = [Path(p) for p in _as_list(source)]
    if kind is not None and kind not in KINDS:
        raise ValueError(f"kind: must be one of {KINDS}, got {kind!r}")
    _check_arguments(expected_rate, min_duration)
    if kind is None:
        return [load_recording(p, channels, expected_rate, min_duration) for p in paths]
    # the kind first: files of the other kind may hold other channels or be shorter
    return select_recordings([load_recording(p) for p in paths], kind, channels,
                             expected_rate, min_duration)


def select_recordings(recordings: Iterable[Recording], kind: str | None = None,
                      channels: Sequence[str] | None = None,
                      expected_rate: float | None = None,
                      min_duration: float | None = None) -> list[Recording]:
    """The loaded trials of ``kind`` (all when None), checked as :func:`load_recording`
    checks a file, with only ``channels``: one read of a folder serves both kinds."""
    if kind is not None and kind not in KINDS:
        raise ValueError(f"kind: must be one of {KINDS}, got {kind!r}")
    _check_arguments(expected_rate, min_duration)
    return [_checked(r, channels, expected_rate, min_duration) for r in recordings
            if kind is None or r.kind == kind]


def _as_list(source: Iterable) -> list:
    items = list(source)
    if not items:
        raise ValueError("source: no recording paths given")
    return items
