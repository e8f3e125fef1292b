"""The study runner: seeded independent trials, executors, resume, summaries.

A study is a :class:`Study`: a name, JSON settings and a set of methods, each a
module-level function ``method(settings, rng) -> {"metrics": {...}, "curves": {...}}``.
Every (method, trial) pair is one task with its own seed derived from the
study seed and the trial index, so results do not depend on the executor, the
number of jobs or the order of completion.  Each finished task is written
atomically to ``DIR/trials/<method>/<trial>.json`` by the parent process; a
rerun with the same arguments loads those and runs only what is missing.  A
trial that raises, is lost when a worker process dies, or cannot be written stops
no other trial; the run then ends in one :class:`TrialsFailed` naming them all
(:mod:`studies.trial_failures`) and writes no summary.

``summary.json`` is a pure function of the trial files.  Its only
non-deterministic entries are the measured ``wall_time_s``.
"""

from __future__ import annotations

import importlib
import json
import operator
import os
import tempfile
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from .executors import run_trials
from .settings import check_mwal_options, differences, merge_settings
from .summary import _jsonable, summarise
from .records import capped_runs, edge_runs, mwal_record, read_record, read_trial
from .trial_failures import FailedTrials, TrialsFailed, WorkerPoolBroken

__all__ = ["Study", "STUDIES", "TrialsFailed", "WorkerPoolBroken", "get_study", "run_study",
           "trial_seed", "summarise", "load_trials", "write_json", "mwal_record",
           "edge_runs", "capped_runs"]

# name -> "module:attribute" of a Study; imported lazily so the CLI starts fast.
STUDIES = {"lqr": "studies.lqr:STUDY", "wrist": "studies.wrist:STUDY",
           "sensors": "studies.sensors:STUDY"}

# mkstemp creates files 0600; write_json gives them the mode open() would.  The umask
# can only be read by setting it, and it is process-wide, so read it once, at import.
_UMASK = os.umask(0o022)
os.umask(_UMASK)


@dataclass
class Study:
    """A named study: default settings, methods and a Markdown table writer."""

    name: str
    settings: dict
    methods: dict[str, Callable]
    default_methods: tuple[str, ...]
    table: Callable[[dict], str] | None = None
    figures: Callable[[dict, Path], list] | None = None
    extra: dict = field(default_factory=dict)
    # methods whose result does not depend on the seed (no random data): run once,
    # and the summary says so instead of repeating identical trials
    seed_independent: tuple[str, ...] = ()
    # settings -> None, raising ValueError naming the field; run before anything is written
    check: Callable[[dict], None] | None = None
    # a method name as given -> the study's own name for it (e.g. "u2+u1" -> "u1+u2"),
    # applied before the lookup; the stored names are the study's
    method_name: Callable[[str], str] | None = None


def get_study(name: str) -> Study:
    """The registered study ``name`` (see :data:`STUDIES`)."""
    if name not in STUDIES:
        raise ValueError(f"study: unknown study {name!r}; known: {', '.join(STUDIES)}")
    module, attr = STUDIES[name].split(":")
    return getattr(importlib.import_module(module), attr)


def trial_seed(seed: int, trial: int) -> int:
    """The seed of trial ``trial``; shared by all methods of that trial."""
    return int(np.random.SeedSequence([int(seed), int(trial)]).generate_state(1)[0])


def write_json(path: Path, data: object) -> None:
    """Write JSON atomically (temporary file in the same folder, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".json")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(data, fh, indent=1, sort_keys=True)
            fh.flush()
            os.fsync(fh.fileno())  # the rename must not land before the data
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def execute_trial(study: str | Study, method: str, trial: int, seed: int, settings: dict) -> dict:
    """Run one (method, trial) task; module-level so that workers can import it.

    ``study`` is a registered name or the :class:`Study` itself (workers unpickle
    it, so its methods must be module-level functions).
    """
    import time

    study = get_study(study) if isinstance(study, str) else study
    rng = np.random.default_rng(trial_seed(seed, trial))
    start = time.perf_counter()
    out = study.methods[method](settings, rng)
    metrics = dict(out.get("metrics", {}))
    metrics["wall_time_s"] = time.perf_counter() - start
    return _jsonable({"method": method, "trial": trial, "seed": trial_seed(seed, trial),
                      "metrics": metrics, "curves": out.get("curves", {})})


# in a study folder: the last run ended with no finished trial, so other settings may take it
NOTHING_FINISHED = "no_finished_trials"


def _trial_files(out: Path) -> bool:
    """Whether ``out`` holds any trial file, finished or being saved."""
    return any((out / "trials").glob("*/*"))


def _client(scheduler: str):
    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise RuntimeError("--scheduler needs dask.distributed: pip install -e '.[dist]'") from exc
    try:
        return Client(scheduler)  # dask's default connection timeout (30 s)
    except (OSError, ValueError) as err:  # TimeoutError is an OSError; a bad address
        raise ValueError(f"scheduler: cannot connect to {scheduler}: {err}") from err


def check_count(name: str, value: object, minimum: int) -> int:
    """``value`` as an int >= ``minimum``; ValueError naming ``name`` otherwise."""
    try:
        if isinstance(value, bool):
            raise TypeError
        number = operator.index(value)  # ints and numpy integers, not 2.5 or "3"
    except TypeError:
        raise ValueError(f"{name}: must be an integer >= {minimum}, got {value!r}") from None
    if number < minimum:
        raise ValueError(f"{name}: must be an integer >= {minimum}, got {number}")
    return number


def make_out_folder(out: Path) -> None:
    """Create the output folder ``out``; ValueError naming ``out`` if that is impossible."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        if out.exists() and not out.is_dir():  # errno 17 "File exists" would not say why
            raise ValueError(f"out: {str(out)!r} is a file, not a folder") from None
        raise ValueError(f"out: cannot use {str(out)!r} as the output folder ({err})") from None


def run_study(study: str | Study, *, methods: Sequence[str] | None = None,
              trials: int = 50, seed: int = 0,
              out: str | Path = "results/study", jobs: int | None = None,
              scheduler: str | None = None, settings: dict | None = None,
              progress: bool = True) -> dict:
    """Run (or resume) a study and write ``summary.json`` and ``table.md`` under ``out``.

    Parameters
    ----------
    study : str or Study
    methods : sequence of str, optional
        Default: the study's default methods.  Each goes through ``study.method_name``.
    trials : int
    seed : int
        Non-negative.
    out : path
    jobs : int, optional
        Local worker processes, >= 1 (default, None: the core count); 1 runs in-process.
    scheduler : str, optional
        Address of a running Dask scheduler; trials run there instead.
    settings : dict, optional
        Overrides of the study's default settings (recorded in the summary).
    progress : bool
        Show a progress bar.

    Returns
    -------
    dict
        The summary.
    """
    spec = get_study(study) if isinstance(study, str) else study
    methods = list(spec.default_methods if methods is None else methods)
    if not methods:
        raise ValueError(f"methods: none given; known for study {spec.name!r}: "
                         f"{', '.join(spec.methods)}")
    if not all(isinstance(m, str) and m.strip() for m in methods):
        raise ValueError(f"methods: an empty method name in {methods!r}; known for study "
                         f"{spec.name!r}: {', '.join(spec.methods)}")
    given = list(methods)
    if spec.method_name is not None:
        methods = [spec.method_name(m) for m in methods]
    twice = sorted({m for m in methods if methods.count(m) > 1})
    if twice:  # each trial would run, and be counted, once per mention
        said = {m: sorted({g for g, c in zip(given, methods) if c == m} - {m}) for m in twice}
        raise ValueError("methods: " + ", ".join(
            m + (f" ({', '.join(said[m])} is {m})" if said[m] else "") for m in twice)
            + " given more than once")
    unknown = [m for m in methods if m not in spec.methods]
    if unknown:
        raise ValueError(f"methods: unknown for study {spec.name!r}: {', '.join(unknown)}; "
                         f"known: {', '.join(spec.methods)}")
    trials = check_count("trials", trials, 1)  # 2.5 is refused, not run as 2 trials
    # checked before study.json is written: a bad seed is no failed trial to rerun
    seed = check_count("seed", seed, 0)
    jobs = (os.cpu_count() or 1) if jobs is None else check_count("jobs", jobs, 1)
    merged = merge_settings(spec.settings, settings)
    unrounded = None
    if "true_weights" in merged:  # checked before JSON turns inf into null
        from mfal.mwal import simplex_weights

        n = len(spec.settings.get("true_weights", merged["true_weights"]))
        w = simplex_weights(merged["true_weights"], n, name="true_weights")
        # 12 digits: (5, 0.3, 4.7) is the study of (0.5, 0.03, 0.47), not 0.47000000000000003
        merged["true_weights"] = [float(f"{v:.12g}") for v in w]
        unrounded = w.tolist()
    cfg = _jsonable(merged)
    check_mwal_options(cfg)
    if spec.check is not None:
        spec.check(cfg)
    # connect first, so that a bad address leaves no output folder behind and a failure
    # prints one clean line; the client closes however the run ends
    with _client(scheduler) if scheduler else nullcontext() as client:
        return _run(spec, methods, trials, seed, Path(out), jobs, client, cfg, unrounded,
                    progress)


def _run(spec, methods, trials, seed, out, jobs, client, cfg, unrounded, progress):
    """The body of :func:`run_study` once its arguments are checked and the client is up."""
    make_out_folder(out)
    identity = {"study": spec.name, "seed": seed, "settings": cfg}
    ident_path = out / "study.json"
    if ident_path.exists():
        stored = read_record(ident_path, ("study", "seed", "settings"))
        # a folder written before the rounding holds the unrounded weights: its own study
        older = {**identity, "settings": {**cfg, "true_weights": unrounded}}
        if unrounded is not None and stored == older:
            cfg = stored["settings"]
        elif stored != identity and (out / NOTHING_FINISHED).exists() and not _trial_files(out):
            # a run that ended with no trial finished (bad settings): nothing to resume.  The
            # marker, not an empty folder, says so: a run still going has no trial files yet
            write_json(ident_path, identity)
        elif stored != identity:
            raise ValueError(f"out: {out} holds a study with other settings or seed "
                             f"({differences(stored, identity)}); choose another --out or "
                             f"delete it")
    else:
        write_json(ident_path, identity)
    (out / NOTHING_FINISHED).unlink(missing_ok=True)  # this run may finish trials
    records: dict[str, list[dict]] = {m: [] for m in methods}
    todo = []
    for m in methods:
        for t in range(1 if m in spec.seed_independent else int(trials)):
            path = out / "trials" / m / f"{t:04d}.json"
            if path.exists():  # checked: a file of another seed or trial is no finished trial
                own = None if m in spec.seed_independent else trial_seed(seed, t)
                records[m].append(read_trial(path, m, t, own))
            else:
                todo.append((m, t))

    failed = FailedTrials()

    def finish(task, rec, error):
        """Save a finished trial at once; a failed or unsaved one is noted, the others go on."""
        if error is not None:
            failed.add(task, error)
        else:
            path = out / "trials" / rec["method"] / f"{rec['trial']:04d}.json"
            try:
                write_json(path, rec)
            except Exception as err:  # disk full, no permission: keep saving the others
                failed.add_unsaved(task, path, err)
            else:
                records[rec["method"]].append(rec)
        if bar:
            bar.update()

    # a registered study travels by name; any other Study object travels whole
    registered = spec.name in STUDIES and get_study(spec.name) is spec
    args = [(spec.name if registered else spec, m, t, seed, cfg) for m, t in todo]
    if progress and todo:
        from tqdm import tqdm
        progress_bar = tqdm(total=len(todo), desc=f"{spec.name} study", unit="trial")
    else:
        progress_bar = nullcontext()
    with progress_bar as bar:  # closed before the summary and the figures
        run_trials(execute_trial, args, todo, client, jobs, finish)
    if failed:
        finished = sum(map(len, records.values()))
        if not finished and not _trial_files(out):
            (out / NOTHING_FINISHED).touch()
        raise failed.error(len(todo), finished, out / "trials")
    summary = summarise(spec.name, int(seed), int(trials), cfg, records)
    for m in methods:
        if m in spec.seed_independent:
            summary["methods"][m]["seed_independent"] = True
    write_json(out / "summary.json", summary)
    write_outputs(spec, summary, out, records)
    return summary


def write_outputs(spec: Study, summary: dict, out: Path,
                  records: dict[str, list[dict]] | None = None) -> list[Path]:
    """``table.md``, the learning curves and the study's figures (listed in ``figures.json``).

    ``records`` are the trial records per method (default: read from ``out/trials``).
    """
    from .report import plot_learning_curves

    if spec.table:
        (out / "table.md").write_text(spec.table(summary))
    records = load_trials(out) if records is None else records
    curves = {m: [r["curves"] for r in sorted(recs, key=lambda r: r["trial"])]
              for m, recs in records.items()
              if m in summary["methods"] and any(r["curves"].get("J_MWAL") for r in recs)}
    figures = []
    if curves:
        figures.append(plot_learning_curves(curves, out / "learning_curves.png",
                                            title=f"{spec.name} study: MWAL learning curves"))
    if spec.figures:
        figures += spec.figures(summary, out)
    write_json(out / "figures.json", [Path(p).name for p in figures])
    return figures


def load_trials(out: str | Path) -> dict[str, list[dict]]:
    """Every finished trial record under ``out/trials``, per method, in trial order."""
    records: dict[str, list[dict]] = {}
    # finished trials only: "0007.json", not a ".tmp-*.json" left by a kill mid-write
    for path in sorted(Path(out, "trials").glob("*/[0-9]*.json")):
        if not path.stem.isdigit():
            continue
        # the seed is the study's (study.json); method and trial must match the file's place
        rec = read_trial(path, path.parent.name, int(path.stem), None)
        records.setdefault(rec["method"], []).append(rec)
    return records
