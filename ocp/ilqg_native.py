"""The ILQG loop in C (``ilqg_driver.c``), called once per solve through ``ctypes``.

The driver is compiled into the same library as the passes (:mod:`ocp.ilqg_build`)
and runs :func:`ocp.ilqg_loop.run_loop`'s logic without returning to Python
between passes: on the study's wrist task that was 14 us of Python per iteration
(against 17 us for the backward pass and 3 us per rollout then) and about 40 us per
solve.  The numpy arrays of the :class:`~ocp.ilqg_loop.Workspace` are passed by
pointer, so the results land where the Python loop leaves them.  The library's
backward sweep (``ilqg_sweep``: the node function called in place over the horizon)
serves both loops: :func:`bound_sweep` binds it for the Python one.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .ilqg_loop import NO_MEMORY, outcome

__all__ = ["DRIVER_SOURCE", "NativeLoop", "bound_sweep", "native_loop", "pack_options",
           "run_native"]

DRIVER_SOURCE = (Path(__file__).with_name("ilqg_driver.c")).read_text()
LOG_COLS = 8  # iteration, cost, expected, actual, mu, alpha, accepted, n_fail
OPTION_ORDER = ("mu_init", "mu_min", "mu_max", "mu_factor", "mu_power", "accept_ratio",
                "full_step_ratio", "tol", "max_iterations", "pick")


class IterationLog(Sequence):
    """The C loop's log rows, one dict per iteration as the Python loop's list holds.

    The dicts are built when read: building them all cost 0.06 ms of a 1.5 ms solve
    (notes-scaling MACCEPA, 85 iterations), more than the loop's other Python.  It
    compares equal to a list of the same dicts; ``list(log)`` is that list (for JSON).
    """

    def __init__(self, rows: np.ndarray):
        self._rows = rows

    def __len__(self) -> int:
        return len(self._rows)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        it, cost, expected, actual, mu, alpha, accepted, n_fail = self._rows[index].tolist()
        entry = {"iteration": int(it), "cost": cost, "expected": expected, "actual": actual,
                 "mu": mu, "alpha": alpha, "accepted": bool(accepted)}
        if n_fail:
            entry["note"] = f"Q_uu not PD at {int(n_fail)} nodes"
        return entry

    def __eq__(self, other) -> bool:
        if isinstance(other, (IterationLog, list)):
            return list(self) == list(other)
        return NotImplemented

    __hash__ = None  # mutable-sequence semantics, as the list it stands for

    def __repr__(self) -> str:
        return repr(list(self))


class NativeLoop:
    """``ilqg_run`` and ``ilqg_sweep`` of a compiled library."""

    def __init__(self, library: str):
        self.library = library
        self._dll = ctypes.CDLL(library)
        self.run = self._dll.ilqg_run
        self.run.restype = ctypes.c_int
        self.run.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int,
                             ctypes.c_void_p]
        self.sweep = self._dll.ilqg_sweep
        self.sweep.restype = ctypes.c_int
        self.sweep.argtypes = [ctypes.c_void_p]


def bound_sweep(library: str, arrays: list, keep: list):
    """The library's backward sweep on ``arrays`` (X, U, k_prev, w, mu, K, k, status), as a
    call without arguments: what the C loop runs, for the Python loop (the same iterates)."""
    sweep = native_loop(library).sweep
    table = (ctypes.c_void_p * len(arrays))(*(a.ctypes.data for a in arrays))
    keep.extend([table, *arrays])
    address, status = ctypes.addressof(table), arrays[-1]

    def backward():
        code = sweep(address)
        if code == NO_MEMORY:
            raise MemoryError("ILQG backward sweep: out of memory")
        if code:  # a pass failed: the loop sees a non-finite status
            status[:] = np.nan
    return backward


def pack_options(opt: dict, alphas: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """The driver's option vector, step lengths and log capacity (once per option set)."""
    options = np.array([float(opt[k]) if k != "pick" else float(opt[k] == "best")
                        for k in OPTION_ORDER])
    options[OPTION_ORDER.index("max_iterations")] = min(int(opt["max_iterations"]), 2**31 - 1)
    # every iteration logs once, plus its failed passes (a larger log is made on demand)
    capacity = min(int(opt["max_iterations"]), 4096) + 2 * int(math.log(max(opt["mu_max"], 2.0))
                                                    / math.log(opt["mu_factor"]) + 2) + 8
    return options, np.ascontiguousarray(alphas, dtype=float), capacity


def _call(ws, packed) -> tuple:
    """Pointer table, sizes, log and counters for this workspace and option set (cached)."""
    cache = ws.__dict__.setdefault("_native", {})
    key = id(packed)
    if key not in cache:
        if len(cache) > 64:  # option sets that were never cached (unhashable options)
            cache.clear()
        options, alphas, capacity = packed
        arrays = (ws.x0, ws.w, ws.X, ws.U, ws.xi, ws.cost, ws.K, ws.k, ws.k_prev, ws.status,
                  ws.Xc, ws.Uc, ws.xic, ws.costc, ws.Xa, ws.Ua, ws.xia, ws.costa, options, alphas)
        table = (ctypes.c_void_p * len(arrays))(*(a.ctypes.data for a in arrays))
        sizes = np.array([ws.X.size, ws.U.size, ws.xi.size, alphas.size], dtype=np.int64)
        log, counts = np.empty((capacity, LOG_COLS)), np.zeros(2, dtype=np.int32)
        # packed holds the option arrays alive; the entry holds everything else
        cache[key] = (packed, table, sizes, log, counts)
    return cache[key]


def run_native(ws, opt: dict, packed: tuple, native: NativeLoop):
    """:func:`ocp.ilqg_loop.run_loop` in C; returns ``(log, iterations, success, message)``.

    ``packed`` is :func:`pack_options` of ``opt``; keep it for the life of the options.
    """
    _, table, sizes, log, counts = _call(ws, packed)
    start = (ws.X.copy(), ws.U.copy(), ws.xi.copy(), ws.cost.copy())

    def run(log):
        counts[:] = 0
        code = native.run(ctypes.addressof(table), sizes.ctypes.data, log.ctypes.data,
                          len(log), counts.ctypes.data)
        return code, int(counts[0])

    reason, n_log = run(log)
    if n_log > len(log):
        # failed passes recurred more often than the log was sized for: the run is
        # deterministic, so repeat it from the same start with room for every entry
        for dst, src in zip((ws.X, ws.U, ws.xi, ws.cost), start):
            dst[:] = src
        log = np.empty((n_log, LOG_COLS))
        reason, n_log = run(log)
    # a copy: the buffer is reused by the next solve of this structure
    return (IterationLog(log[:n_log].copy()), int(counts[1]), *outcome(reason, opt["mu_max"]))


_LOOPS: dict = {}


def native_loop(library: str) -> NativeLoop:
    """The C loop of a compiled library (loaded once per process)."""
    if library not in _LOOPS:
        _LOOPS[library] = NativeLoop(library)
    return _LOOPS[library]
