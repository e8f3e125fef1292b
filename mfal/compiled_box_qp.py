"""The greedy step's 2-D box QP compiled with gcc (``box_qp_2d.c``), numpy's results bit for bit.

:func:`mfal.greedy._box_qp_2d` runs 25 times per model-free oracle call on a few hundred
states, where numpy's per-call overhead, not arithmetic, sets its time (about 100 us);
the same operations in C take about 10 us.  Built once per machine into the disk cache
of :mod:`ocp.ilqg_gcc` (strict IEEE order, no contraction, so every row rounds as in
numpy).  Without gcc, or if the build fails, :func:`box_qp_2d` is ``None`` after one
warning, and the greedy step keeps numpy: the same numbers either way.
"""

from __future__ import annotations

import ctypes
import subprocess
import threading
import warnings
from pathlib import Path

import numpy as np

__all__ = ["box_qp_2d", "compiled"]

SOURCE = Path(__file__).with_name("box_qp_2d.c").read_text()
# each operation rounded once, as numpy's elementwise loops do: no FMA contraction, no
# reassociation or reciprocals (none of -ffast-math)
FLAGS = ("-O2", "-march=native", "-ffp-contract=off", "-fno-semantic-interposition")
_KERNEL: list = []  # [ctypes function or None], loaded once per process
_LOCK = threading.Lock()


def compiled():
    """The compiled kernel (a ctypes function), or ``None`` without a working gcc."""
    if not _KERNEL:
        with _LOCK:
            if not _KERNEL:
                _KERNEL.append(_load())
    return _KERNEL[0]


def _load():
    from ocp.ilqg_gcc import build_library, default_cache_dir, gcc_failure

    try:
        lib = ctypes.CDLL(build_library(SOURCE, default_cache_dir(), "mfal_box_qp_2d", FLAGS))
    except (OSError, subprocess.CalledProcessError) as error:
        warnings.warn(f"greedy step: the compiled 2-D box QP is unavailable ({gcc_failure(error)});"
                      f" using numpy (same results, slower)")
        return None
    kernel = lib.mfal_box_qp_2d
    kernel.restype = None
    kernel.argtypes = [ctypes.c_void_p] * 5 + [ctypes.c_long] + [ctypes.c_void_p] * 2
    return kernel


def box_qp_2d(H, g, c, lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """:func:`mfal.greedy._box_qp_2d` by the compiled kernel (call :func:`compiled` first)."""
    H, g, c = (np.ascontiguousarray(v, dtype=float) for v in (H, g, c))
    lower, upper = (np.ascontiguousarray(v, dtype=float) for v in (lower, upper))
    P = len(g)
    u, q = np.empty((P, 2)), np.empty(P)
    _KERNEL[0](H.ctypes.data, g.ctypes.data, c.ctypes.data, lower.ctypes.data,
               upper.ctypes.data, P, u.ctypes.data, q.ctypes.data)
    return u, q
