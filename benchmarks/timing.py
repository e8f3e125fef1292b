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


def arguments(doc: str, out: str, **counts):
    """Parse ``--<name> VALUE`` options of their defaults' types and ``--out FILE.md``."""
    import argparse

    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    for name, default in counts.items():
        ap.add_argument(f"--{name}", type=type(default), default=default)
    ap.add_argument("--out", default=out)
    return ap.parse_args()


def write_results(path: str, title: str, script: str, intro: str, lines: list[str]) -> None:
    """Write a results file (title, the commit it was measured at, ``intro``, ``lines``)
    and print it, through :class:`Report`."""
    report = Report(path)
    for line in [f"# {title}", "", f"Written by `benchmarks/{script}` at `{commit()}`. {intro}",
                 "", *lines]:
        report(line)
    report.save()


def commit() -> str:
    """The short hash of HEAD, ``-dirty`` when the tree has uncommitted changes (the code
    measured may then not be HEAD's), or ``"unknown"`` outside a git checkout."""
    return subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True,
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
