"""Shared by the benchmark scripts: the median wall time of repeated calls."""

import time

import numpy as np


def timed(fn, repeats: int = 7) -> float:
    """Median wall time [s] of ``repeats`` calls of ``fn()``."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))
