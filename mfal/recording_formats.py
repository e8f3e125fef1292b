"""Reading the two recording encodings (CSV with ``# key=value`` metadata, ``.npz``
without pickle) into columns and metadata, before :class:`mfal.recordings.Recording`
validates them.  The format is described in :mod:`mfal.recordings`."""

from __future__ import annotations

import csv
import io
import re
import zipfile
import zlib
from pathlib import Path

import numpy as np

_RESERVED = ("sample_rate", "kind", "start_label", "angle_unit")
_ARRAYS = ("time", "angle", "emg", "channels")  # the .npz array names
_NPZ_ERRORS = (ValueError, TypeError, OSError, EOFError, zipfile.BadZipFile, zlib.error)


def _reserved_variant(key: str) -> str | None:
    """The reserved key that ``key`` is, up to case, ``-``/space for ``_`` and a plural s."""
    def norm(k):
        k = re.sub(r"[-\s]+", "_", k.strip().lower())
        return k[:-1] if k.endswith("s") else k
    return next((r for r in _RESERVED if norm(r) == norm(key)), None)


def _metadata(where: str, meta: dict) -> dict:
    for key in ("sample_rate", "kind"):
        if key not in meta:
            raise ValueError(f"{where}: {key}: missing from the metadata")
    try:
        rate = float(meta["sample_rate"])
    except ValueError:
        raise ValueError(f"{where}: sample_rate: not a number: {meta['sample_rate']!r}") from None
    unit = meta.get("angle_unit", "rad")
    if unit not in ("rad", "deg"):
        raise ValueError(f"{where}: angle_unit: must be 'rad' or 'deg', got {unit!r}")
    extra = {k: v for k, v in meta.items() if k not in _RESERVED}
    return {"sample_rate": rate, "kind": meta["kind"], "start_label": meta.get("start_label", ""),
            "unit": unit, "metadata": extra}


def _read_csv(path: Path) -> tuple[dict, list[str], np.ndarray]:
    # utf-8-sig: a leading byte-order mark (Excel writes one) would hide line 1's '#'
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as err:  # e.g. cp1252 from a spreadsheet, with a degree sign
        raise ValueError(f"{path}: not UTF-8 text (byte {err.start}: {err.reason}); save the "
                         f"CSV as UTF-8") from None
    lines = text.splitlines()
    meta, i = {}, 0
    while i < len(lines) and lines[i].startswith("#"):
        entry = lines[i][1:].strip()
        if entry:
            if "=" not in entry:
                raise ValueError(f"{path}: metadata line {i + 1}: expected '# key=value', "
                                 f"got {lines[i]!r}")
            key, value = (part.strip() for part in entry.split("=", 1))
            if key in meta:
                raise ValueError(f"{path}: metadata line {i + 1}: key {key!r} given twice")
            near = _reserved_variant(key)
            if near and near != key:
                raise ValueError(f"{path}: metadata line {i + 1}: key {key!r} looks like a "
                                 f"misspelt {near!r}; fix it or choose a distinct name")
            meta[key] = value
        i += 1
    if i >= len(lines):
        raise ValueError(f"{path}: header: no column header row after the metadata")
    header = [c.strip() for c in next(csv.reader([lines[i]]))]
    twice = sorted({c for c in header if header.count(c) > 1})
    if twice:
        raise ValueError(f"{path}: header: duplicate column(s) {twice}")
    late = [j + 1 for j in range(i + 1, len(lines)) if lines[j].lstrip().startswith("#")]
    if late:  # loadtxt would skip them as comments, and their metadata would be lost
        raise ValueError(f"{path}: line {late[0]}: a '#' line after the header; metadata "
                         f"goes before it")
    body = "\n".join(lines[i + 1:])
    if not body.strip():
        raise ValueError(f"{path}: data: no sample rows after the header")
    try:
        data = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2)
    except ValueError as err:
        raise ValueError(f"{path}: data: unreadable row {_bad_row(lines, i + 1, len(header), err)}"
                         ) from None
    if data.size == 0:
        raise ValueError(f"{path}: data: no sample rows after the header")
    if data.shape[1] != len(header):
        raise ValueError(f"{path}: data: unreadable row {_bad_row(lines, i + 1, len(header))}")
    return meta, header, data


def _bad_row(lines: list[str], start: int, ncols: int, err: Exception | None = None) -> str:
    """Where and why ``lines[start:]`` do not read as rows of ``ncols`` numbers, as a file line
    number: numpy's own message counts rows of the data, not lines, and advises ``usecols``,
    which :func:`mfal.recordings.load_recording` does not have."""
    for j in range(start, len(lines)):
        if not lines[j]:  # loadtxt skips empty lines
            continue
        cells = lines[j].split("#", 1)[0].split(",")  # loadtxt drops a trailing comment
        if len(cells) != ncols:
            return (f"at line {j + 1}: {len(cells)} value{'s' * (len(cells) != 1)}, "
                    f"the header has {ncols} columns")
        for cell in cells:
            if not cell.strip():
                return f"at line {j + 1}: an empty value"
            try:  # numpy's parser, which the whole body was read with
                np.loadtxt([cell], delimiter=",")
            except ValueError:
                return f"at line {j + 1}: {cell.strip()!r} is not a number"
    return f"({str(err).split(';')[0]})"  # not found line by line: numpy's reason, no advice


def _from_columns(where: str, meta: dict, header: list[str], data: np.ndarray) -> dict:
    for col in ("time", "angle"):
        if col not in header:
            raise ValueError(f"{where}: {col}: column missing (header: {header})")
    channels = [c for c in header if c not in ("time", "angle")]
    return {"time": data[:, header.index("time")], "angle": data[:, header.index("angle")],
            "emg": data[:, [header.index(c) for c in channels]].reshape(len(data), len(channels)),
            "channels": channels, "meta": meta}


def _read_npz(path: Path) -> dict:
    if not zipfile.is_zipfile(path):  # np.load would try it as .npy or pickle, and say that
        raise ValueError(f"{path}: not a readable .npz recording: not a valid .npz (zip) "
                         f"archive{' (the file is empty)' if path.stat().st_size == 0 else ''}")
    try:
        f = np.load(path, allow_pickle=False)
    except _NPZ_ERRORS as err:  # a zip with a corrupt directory, ...
        raise ValueError(f"{path}: not a readable .npz recording ({err or type(err).__name__})"
                         ) from None
    with f:
        stored = {k: _npz_array(path, f, k) for k in f.files}
    for name in ("time", "angle", "emg"):
        # text, complex, ...; and booleans, which are no measurement
        if name in stored and stored[name].dtype.kind not in "iuf":
            raise ValueError(f"{path}: {name}: expected real numbers, got dtype "
                             f"{stored[name].dtype}")
    missing = [k for k in _ARRAYS if k not in stored]
    if missing:
        raise ValueError(f"{path}: {', '.join(missing)}: array(s) missing")
    return {**{k: stored[k] for k in ("time", "angle", "emg")},
            "channels": [_text(c) for c in np.atleast_1d(stored["channels"])],
            "meta": {k: _text(v[()]) for k, v in stored.items() if k not in _ARRAYS}}


def _npz_array(path: Path, f, key: str) -> np.ndarray:
    try:
        return f[key]
    except _NPZ_ERRORS as err:  # an object array, a corrupt or truncated member, ...
        # numpy names allow_pickle only when the array would need unpickling, never done here
        why = ("an object array, refused since reading it would unpickle it; store numbers or "
               "unicode strings" if "allow_pickle" in str(err) else err or type(err).__name__)
        raise ValueError(f"{path}: {key}: not a readable .npz array ({why})") from None


def _text(value) -> str:
    """A stored string (bytes are decoded, not written as ``"b'...'"``)."""
    return value.decode() if isinstance(value, (bytes, np.bytes_)) else str(value)
