"""Shared by the benchmark scripts: the median wall time of repeated calls, and the report."""

import time
from pathlib import Path

import numpy as np


def timed(fn, repeats: int = 7) -> float:
    """Median wall time [s] of ``repeats`` calls of ``fn()``."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


class Report:
    """``out(line)`` prints a line of the results file and keeps it; ``save()`` writes it."""

    def __init__(self, path: Path):
        self.path, self.lines = Path(path), []

    def __call__(self, line: str = "") -> None:
        print(line, flush=True)
        self.lines.append(line)

    def save(self) -> None:
        self.path.write_text("\n".join(self.lines) + "\n")
