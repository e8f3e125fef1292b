"""Shared by the benchmark scripts: the median wall time of repeated calls, a timed study, the
commit a results file was written at, and the report."""

import subprocess
import tempfile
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


def timed_study(name: str, **kw) -> tuple[dict, float]:
    """``run_study`` (seed 0) into a temporary folder; its summary and wall time [s]."""
    from studies.runner import run_study

    with tempfile.TemporaryDirectory() as out:
        t = time.perf_counter()
        summary = run_study(name, seed=0, out=out, progress=False, **kw)
        return summary, time.perf_counter() - t


def commit() -> str:
    """The short hash of HEAD, or ``"unknown"`` outside a git checkout."""
    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip() or "unknown"


class Report:
    """``out(line)`` prints a line of the results file and keeps it; ``save()`` writes it."""

    def __init__(self, path: Path):
        self.path, self.lines = Path(path), []

    def __call__(self, line: str = "") -> None:
        print(line, flush=True)
        self.lines.append(line)

    def save(self) -> None:
        self.path.write_text("\n".join(self.lines) + "\n")
