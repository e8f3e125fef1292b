"""How a study run reports trials that did not end up on disk.

A trial can fail three ways: its method raises, the worker pool breaks before it
finishes, or its finished record cannot be written.  None of them stops the
other trials; at the end of the run one :class:`TrialsFailed` names them all in a
one-line message, and a rerun resumes from the trials that were saved.
"""

from __future__ import annotations

from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

__all__ = ["TrialsFailed", "WorkerPoolBroken", "FailedTrials"]

# shown when a worker process dies: every trial still pending then fails alike
POOL_BROKE = ("the worker pool broke, so {count} of {total} trials did not finish: a worker "
              "process died (killed, out of memory, or a main script without an "
              "`if __name__ == \"__main__\":` guard, which spawned worker processes need)")


class TrialsFailed(RuntimeError):
    """Some trials failed or were not saved; every other trial finished and was saved.

    ``failures`` holds ``(method, trial, exception)`` per trial that is not on disk,
    in (method, trial) order, with the exception's full text: the one the trial
    raised, the one writing its file raised (``unsaved`` also holds
    ``(method, trial, path, exception)`` for those), or ``BrokenProcessPool``.
    """

    def __init__(self, message: str, failures: list, unsaved: list | None = None):
        super().__init__(message)
        self.failures = failures
        self.unsaved = unsaved or []


class WorkerPoolBroken(TrialsFailed):
    """The local worker pool broke (a worker process died) before every trial finished."""


def _reason(exc: BaseException) -> str:
    """``Type: first line of the message``: the summary stays on one line."""
    lines = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {lines[0]}" if lines else type(exc).__name__


def _trials(count: int, kind: str) -> str:
    return f"{count} {kind} trial{'' if count == 1 else 's'}"


class FailedTrials:
    """The trials of one run that did not end up on disk, by how they failed."""

    def __init__(self):
        self.raised: list[tuple[str, int, BaseException]] = []     # the method raised
        self.broken: list[tuple[str, int, BaseException]] = []     # lost with the pool
        self.unsaved: list[tuple[str, int, Path, BaseException]] = []  # finished, not written

    def __bool__(self) -> bool:
        return bool(self.raised or self.broken or self.unsaved)

    def add(self, task: tuple[str, int], error: BaseException) -> None:
        """Note a trial that did not finish."""
        lost = self.broken if isinstance(error, BrokenProcessPool) else self.raised
        lost.append((*task, error))

    def add_unsaved(self, task: tuple[str, int], path: Path, error: BaseException) -> None:
        """Note a finished trial whose record could not be written to ``path``."""
        self.unsaved.append((*task, path, error))

    def error(self, total: int, saved: int, trials_dir: Path) -> TrialsFailed:
        """The error to raise: one line naming every failure, chained to the first trial's.

        ``total`` trials were to run this time; ``saved`` records are on disk
        (including those of earlier runs) under ``trials_dir``.
        """
        raised, broken, unsaved = (sorted(rows, key=lambda row: row[:2])
                                   for rows in (self.raised, self.broken, self.unsaved))

        def listing(rows, text):
            shown = "; ".join(text(*row) for row in rows[:3])
            return f"{shown}{'; ...' if len(rows) > 3 else ''}"

        parts = []
        if raised:
            parts.append(f"{len(raised)} of {total} trials failed ("
                         + listing(raised, lambda m, t, e: f"{m} trial {t}: {_reason(e)}") + ")")
        if broken:
            parts.append(POOL_BROKE.format(count=len(broken), total=total))
        if unsaved:
            parts.append(f"{_trials(len(unsaved), 'finished')} could not be saved ("
                         + listing(unsaved, lambda m, t, p, e: f"{m} trial {t}: {p}: {_reason(e)}")
                         + ")")
        message = (f"{'; '.join(parts)}; no new summary is written (a summary.json already "
                   f"there is an earlier run's); {_trials(saved, 'finished')} "
                   f"{'is' if saved == 1 else 'are'} saved under {trials_dir} and a rerun "
                   "resumes from them")
        lost = sorted([*raised, *broken, *((m, t, e) for m, t, _, e in unsaved)],
                      key=lambda row: row[:2])
        err = (WorkerPoolBroken if broken else TrialsFailed)(message, lost, unsaved)
        # as `raise err from cause`: the first trial's own traceback, shown once; the
        # pool's error has none worth showing
        err.__cause__ = raised[0][2] if raised else None
        err.__suppress_context__ = True
        return err
