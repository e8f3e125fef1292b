"""Where a study's trials run: a Dask cluster, this process, or a pool of spawn workers.

Each outcome, a trial record or the error a trial raised, goes to the runner's ``finish``
as it completes, so finished work is saved however the run ends.  Ctrl-C stops a pool at
once and terminates only its own workers; on Linux the workers also die with a parent
killed by SIGKILL.
"""

from __future__ import annotations

import os
import signal
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable

__all__ = ["run_trials"]


def single_threaded(execute_trial: Callable, *args) -> dict:
    """``execute_trial(*args)`` with one BLAS thread, whichever executor runs it.

    Dask's workers start with one BLAS thread, local processes with the machine's count, and
    a different count sums products in another order: the planning learner's L-BFGS-B and
    MWAL's iterations then grew a difference of 1e-16 into 1e-4 in the learnt weights
    (``mf_plan``, Dask against local). Trials run in parallel processes, so one thread each
    is also what the cores allow.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return execute_trial(*args)


def outcome(result: Callable[[], dict]) -> tuple[dict | None, Exception | None]:
    """``(record, None)`` from a trial's result getter, or ``(None, the error it raised)``."""
    try:
        return result(), None
    except Exception as exc:  # one trial's failure must not discard the others' work
        return None, exc


def _end_with_parent(parent: int) -> None:
    """Pool-worker initializer: on Linux, die with the study's process.

    A parent killed by SIGKILL cannot stop its pool; without this its idle workers lived on,
    re-parented. ``PR_SET_PDEATHSIG`` sends them SIGTERM instead. Elsewhere a no-op.
    """
    ppid = os.getppid()
    # not a direct child (spawned through a wrapper that forks, multiprocessing's
    # set_executable): the signal would follow the wrapper, so leave the worker alone
    if not sys.platform.startswith("linux") or ppid != parent:
        return
    import ctypes

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # no prctl in this libc: keep the old behaviour
        return
    if os.getppid() != ppid:  # the parent died before prctl took effect
        os._exit(1)


def run_trials(execute_trial: Callable, args: list, todo: list, client, jobs: int,
               finish: Callable) -> None:
    """Run ``execute_trial(*a)`` for each of ``args`` on the Dask ``client``, in-process, or on
    a local spawn pool of ``jobs`` workers, handing each outcome to
    ``finish(task, record, error)`` as it completes (``todo`` names the tasks)."""
    if client is not None:
        from distributed import as_completed as dask_completed
        futures = {client.submit(single_threaded, execute_trial, *a, pure=False): task
                   for a, task in zip(args, todo)}
        for fut in dask_completed(list(futures)):
            finish(futures[fut], *outcome(fut.result))
    elif jobs == 1 or len(args) <= 1:
        for a, task in zip(args, todo):
            finish(task, *outcome(lambda a=a: single_threaded(execute_trial, *a)))
    else:
        import multiprocessing as mp
        theirs = set(mp.active_children())  # the caller's own processes are left alone
        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"),
                                 initializer=_end_with_parent, initargs=(os.getpid(),)) as pool:
            futures = {pool.submit(single_threaded, execute_trial, *a): task
                       for a, task in zip(args, todo)}
            try:
                for fut in as_completed(futures):
                    # exception(), not result(): the pool's one BrokenProcessPool, raised
                    # once per pending trial, would grow a traceback per trial
                    error = fut.exception()
                    finish(futures[fut], fut.result() if error is None else None, error)
            except KeyboardInterrupt:  # stop now: the pool's exit would run the queue,
                pool.shutdown(wait=False, cancel_futures=True)  # and the interpreter's
                for worker in set(mp.active_children()) - theirs:  # wait for the
                    worker.terminate()                               # running trials
                raise
