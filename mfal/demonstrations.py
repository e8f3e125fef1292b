"""Demonstration and transition data, and the expert's feature expectations (eq. 5).

Both containers are plain validated arrays with one control period ``dt``.
Files are ``.npz`` (read with ``allow_pickle=False``) or CSV; nothing is unpickled.
"""

from __future__ import annotations

import csv
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from ocp.features import CostBasis

__all__ = ["Demonstrations", "Transitions", "feature_expectations",
           "load_demonstrations", "check_array", "check_flag", "check_numbers", "check_real",
           "check_whole"]


def check_array(name: str, value: ArrayLike, ndim: int) -> np.ndarray:
    """A finite float array with ``ndim`` dimensions, or a ``ValueError`` naming ``name``."""
    if isinstance(value, (list, tuple)) and len(value) and hasattr(value[0], "__len__"):
        lengths = {np.shape(v) for v in value}
        if len(lengths) > 1:
            raise ValueError(f"{name}: ragged input, element shapes differ: {sorted(lengths)}")
    arr = np.asarray(value, dtype=float)
    if arr.ndim != ndim:
        raise ValueError(f"{name}: expected a {ndim}-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(arr.size - np.count_nonzero(np.isfinite(arr)))
        raise ValueError(f"{name}: contains {bad} non-finite value(s) (NaN or inf)")
    return arr


def _scalar(value):
    """A numeric 0-d array as its Python scalar (``np.array(0.5)`` is a number too)."""
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "biuf":
        return value.item()
    return value


def check_flag(name: str, value: object) -> bool:
    """``value`` as a bool: only True or False (``"no"`` would read as True)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}: expected True or False, got {value!r}")
    return bool(value)


def check_real(name: str, value: object, *, minimum: float | None = None, positive: bool = False,
               need: str | None = None) -> float:
    """``value`` as a finite float (not a bool or a string), at least ``minimum`` or > 0
    with ``positive``; ValueError naming ``name`` otherwise (``need``, e.g. ``"must be a
    positive number of seconds"``, words both failures alike)."""
    value = _scalar(value)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer,
                                                                      np.floating)):
        raise ValueError(f"{name}: {need or 'must be a number'}, got {value!r}")
    v = float(value)
    if not np.isfinite(v) or (positive and not v > 0) or (minimum is not None and v < minimum):
        need = need or "must be " + ("positive and finite" if positive else (
            f"finite and >= {minimum}" if minimum is not None else "finite"))
        raise ValueError(f"{name}: {need}, got {value!r}")
    return v


def check_numbers(name: str, value: ArrayLike) -> np.ndarray:
    """``value`` as a float array, or a ValueError naming ``name`` (numpy would read
    ``"1"`` and ``True`` as numbers; they are not here)."""
    try:
        arr = np.asarray(value)
        if arr.dtype.kind in "bUSV":
            raise TypeError
        return np.asarray(arr, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected numbers, got {value!r}"[:300]) from None


def check_whole(name: str, value: object, minimum: int, need: str | None = None) -> int:
    """``value`` as an int >= ``minimum`` (an int or a whole float); ValueError naming
    ``name`` otherwise (``need`` words it, e.g. ``"must be a positive integer"``)."""
    value = _scalar(value)
    try:
        ok = (not isinstance(value, (bool, np.bool_, str, bytes)) and int(value) == value
              and value >= minimum)
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise ValueError(f"{name}: {need or f'must be an integer >= {minimum}'}, got {value!r}")
    return int(value)


def _check_dt(dt) -> float:
    """The control period: a positive finite number of seconds (not a bool or a string)."""
    return check_real("dt", dt, positive=True,
                      need="must be a positive finite number (seconds)")


@dataclass(frozen=True, eq=False)
class Demonstrations:
    """``K`` trajectories of ``N`` steps: ``x`` (K, N+1, nx), ``u`` (K, N, nu), period ``dt``."""

    x: np.ndarray
    u: np.ndarray
    dt: float

    def __post_init__(self):
        x = check_array("demonstrations.x", self.x, 3)
        u = check_array("demonstrations.u", self.u, 3)
        if u.shape[0] != x.shape[0] or u.shape[1] + 1 != x.shape[1]:
            raise ValueError(f"demonstrations: x must be (K, N+1, nx) and u (K, N, nu); "
                             f"got x {x.shape}, u {u.shape}")
        if x.shape[0] < 1:
            raise ValueError(f"demonstrations: K = 0 trajectories (x {x.shape}); need at least "
                             f"one")
        if u.shape[1] < 1:
            raise ValueError("demonstrations: need at least one step")
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "u", u)
        object.__setattr__(self, "dt", _check_dt(self.dt))

    K = property(lambda self: self.x.shape[0])
    horizon = property(lambda self: self.u.shape[1])
    start_states = property(lambda self: self.x[:, 0])

    def save(self, path: str | Path) -> Path:
        """Write an ``.npz`` file (no pickled objects); returns its path.

        ``.npz`` is appended when missing, as :func:`numpy.savez` does, and the
        returned path is the one :func:`load_demonstrations` reads.
        """
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        np.savez(path, x=self.x, u=self.u, dt=self.dt)
        return path


def load_demonstrations(path: str | Path) -> Demonstrations:
    """Read demonstrations from ``.npz`` (keys ``x``, ``u``, ``dt``) or CSV.

    CSV columns: ``trajectory, step, x0..x{nx-1}, u0..u{nu-1}`` (in any order, numbered
    from 0 without gaps), with a first comment line ``# dt=<seconds>``; a trajectory's
    last row (step ``N``) has empty controls.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: path: no such file")
    if path.suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as f:
                missing = {"x", "u", "dt"} - set(f.files)
                if missing:
                    raise ValueError(f"{path}: missing array(s) {', '.join(sorted(missing))}")
                if f["dt"].size != 1:
                    raise ValueError(f"{path}: dt: expected one number, got shape "
                                     f"{f['dt'].shape}")
                return Demonstrations(f["x"], f["u"], float(f["dt"].ravel()[0]))
        except (OSError, EOFError, zipfile.BadZipFile) as err:
            raise ValueError(f"{path}: not a readable .npz file ({err or type(err).__name__})"
                             ) from None
    with open(path, newline="") as fh:
        first = fh.readline().strip()
        if not first.startswith("# dt="):
            raise ValueError(f"{path}: first line must be '# dt=<seconds>', got {first!r}")
        try:
            dt = float(first[5:])
        except ValueError:
            raise ValueError(f"{path}: dt: not a number of seconds: {first[5:]!r}") from None
        reader = csv.reader(fh)
        header = [c.strip() for c in next(reader, [])]
        while header and not header[-1]:  # a trailing comma
            header.pop()
        rows = []
        for r in reader:
            cells = [c.strip() for c in r]
            while len(cells) > len(header) and not cells[-1]:
                cells.pop()
            if not any(cells):  # blank lines, as csv.DictReader skips them
                continue
            if len(cells) > len(header):
                raise ValueError(f"{path}: line {reader.line_num + 1}: {len(cells)} values, "
                                 f"the header names {len(header)} columns")
            # a short row leaves its last cells empty: fine for a trajectory's final controls
            rows.append(dict(zip(header, cells + [""] * (len(header) - len(cells)))))
    if not rows:
        raise ValueError(f"{path}: no data rows")
    xs, us = _numbered(path, header, "x"), _numbered(path, header, "u")
    missing = [c for c in ("trajectory", "step") if c not in header]
    other = [c for c in header if c not in ("trajectory", "step", *xs, *us)]
    if missing or other or len(set(header)) != len(header):
        raise ValueError(f"{path}: header: expected trajectory, step, x0.., u0.. once each; "
                         f"missing {missing}, unknown {other}, header {header}")
    trajectories: dict[str, list] = {}
    for r in rows:
        trajectories.setdefault(r["trajectory"], []).append(r)
    X, U = [], []
    try:
        for key, rs in trajectories.items():
            rs.sort(key=lambda r: int(r["step"]))
            steps = [int(r["step"]) for r in rs]
            if steps != list(range(len(rs))):
                raise ValueError(f"{path}: trajectory {key!r}: steps must run 0..N once each, "
                                 f"got {steps}")
            X.append([[float(r[c]) for c in xs] for r in rs])
            U.append([[float(r[c]) for c in us] for r in rs[:-1]])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: trajectory {key!r}: non-numeric entry ({exc})") from None
    return Demonstrations(check_array("demonstrations.x", X, 3),
                          check_array("demonstrations.u", U, 3), dt)


def _numbered(path, header: list[str], prefix: str) -> list[str]:
    """The columns ``prefix0, prefix1, ...`` in index order; gaps are an error."""
    found = sorted((int(c[1:]), c) for c in header if re.fullmatch(prefix + r"\d+", c))
    if [i for i, _ in found] != list(range(len(found))):
        raise ValueError(f"{path}: header: columns {prefix}0.. must be numbered from 0 "
                         f"without gaps or repeats, got {[c for _, c in found]}")
    return [c for _, c in found]


@dataclass(frozen=True, eq=False)
class Transitions:
    """Recorded one-step transitions ``(x_m, u_m) -> x_next_m`` with period ``dt``."""

    x: np.ndarray
    u: np.ndarray
    x_next: np.ndarray
    dt: float

    def __post_init__(self):
        x = check_array("transitions.x", self.x, 2)
        u = check_array("transitions.u", self.u, 2)
        xn = check_array("transitions.x_next", self.x_next, 2)
        if not (x.shape[0] == u.shape[0] == xn.shape[0]) or x.shape != xn.shape:
            raise ValueError(f"transitions: x (M, nx), u (M, nu), x_next (M, nx) must agree; "
                             f"got {x.shape}, {u.shape}, {xn.shape}")
        for k, v in (("x", x), ("u", u), ("x_next", xn)):
            object.__setattr__(self, k, v)
        object.__setattr__(self, "dt", _check_dt(self.dt))

    M = property(lambda self: self.x.shape[0])
    nx = property(lambda self: self.x.shape[1])
    nu = property(lambda self: self.u.shape[1])

    def subset(self, index: slice | ArrayLike) -> "Transitions":
        """The transitions at rows ``index``, as a new :class:`Transitions`."""
        return Transitions(self.x[index], self.u[index], self.x_next[index], self.dt)

    def running_costs(self, basis: CostBasis) -> np.ndarray:
        """Each transition's running features times ``dt``: (M, n_running)."""
        return basis.running_values(self.x, self.u, self.x_next, self.dt) * self.dt

    def terminal_costs(self, basis: CostBasis) -> np.ndarray:
        """Terminal features at ``x_next``: (M, n_terminal)."""
        return basis.terminal_values(self.x_next)


def feature_expectations(demonstrations: Demonstrations, basis: CostBasis) -> np.ndarray:
    """The expert's value vector ``ve_i = mean_k xi_i(x^k, u^k)`` (eq. 5)."""
    if not isinstance(demonstrations, Demonstrations):
        raise TypeError(f"demonstrations: expected mfal Demonstrations, got "
                         f"{type(demonstrations).__name__}")
    if not isinstance(basis, CostBasis):
        raise TypeError(f"basis: expected an ocp.features.CostBasis (the cost features), got "
                         f"{type(basis).__name__} {basis!r}"[:200])
    xi = basis.evaluate(demonstrations.x, demonstrations.u, demonstrations.dt)
    return xi.mean(axis=0)
