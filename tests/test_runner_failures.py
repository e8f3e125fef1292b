"""The runner's failure paths: a broken worker pool, multi-line errors, an unclosed Dask
client, a trial file that cannot be written.  Each ends in one one-line TrialsFailed, keeps
every other finished trial on disk and writes no summary; a rerun resumes."""

import errno
import json
import os
import subprocess
import sys
import traceback
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import numpy as np
import pytest

import studies.runner as runner
from studies.runner import Study, TrialsFailed, WorkerPoolBroken, run_study, trial_seed

ROOT = Path(__file__).resolve().parents[1]


def _draw(settings, rng):
    x = rng.random()
    if Path(settings["die_flag"]).exists() and round(x, 12) in settings["die_draws"]:
        os._exit(1)  # a worker killed (OOM killer, kill -9) dies without a word
    if round(x, 12) in settings["fail_draws"]:
        raise ValueError(f"bad draw {x:.3f}\nsecond line of the message\nthird line")
    return {"metrics": {"x": x}}


def _study(tmp_path, **settings):
    flag = tmp_path / "die"
    return Study(name="draws", methods={"a": _draw}, default_methods=("a",),
                 settings={"die_flag": str(flag), "die_draws": [], "fail_draws": [], **settings})


def _draws(trials):
    return [np.random.default_rng(trial_seed(0, t)).random() for t in range(trials)]


def _saved(out):
    return sorted(p.name for p in (out / "trials" / "a").glob("*.json"))


def _values(summary):
    return summary["methods"]["a"]["x"]["values"]


def test_a_killed_worker_gives_one_error_and_a_rerun_resumes(tmp_path):
    (tmp_path / "die").touch()
    study = _study(tmp_path, die_draws=[round(_draws(6)[3], 12)])   # trial 3 kills its worker
    with pytest.raises(WorkerPoolBroken) as info:
        run_study(study, trials=6, out=tmp_path / "run", jobs=2, progress=False)
    err = info.value
    saved = _saved(tmp_path / "run")
    lost = [(m, t) for m, t, _ in err.failures]
    assert ("a", 3) in lost and "0003.json" not in saved
    assert len(lost) + len(saved) == 6                  # every trial saved or named lost
    assert all(isinstance(e, BrokenProcessPool) for *_, e in err.failures)
    message = str(err)
    assert "\n" not in message
    assert message.startswith(f"the worker pool broke, so {len(lost)} of 6 trials did not "
                              "finish: a worker process died (killed, out of memory, or a main "
                              "script without an `if __name__ == \"__main__\":` guard")
    assert message.endswith(f"{len(saved)} finished trials are saved under "
                            f"{tmp_path / 'run' / 'trials'} and a rerun resumes from them")
    # one traceback, no chain of the pool's error re-raised once per pending trial
    shown = "".join(traceback.format_exception(err))
    assert shown.count("Traceback") == 1 and "BrokenProcessPool" not in shown
    assert err.__cause__ is None
    assert not (tmp_path / "run" / "summary.json").exists()

    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "run" / "trials").glob("*/*.json")}
    (tmp_path / "die").unlink()
    resumed = run_study(study, trials=6, out=tmp_path / "run", jobs=2, progress=False)
    assert all(p.stat().st_mtime_ns == mtime for p, mtime in stamps.items())
    clean = run_study(study, trials=6, out=tmp_path / "clean", jobs=1, progress=False)
    assert _values(resumed) == _values(clean) == _draws(6)


SCRIPT_WITHOUT_GUARD = """\
import sys
sys.path[:0] = [{root!r}, {tests!r}]
from studies.runner import run_study
from test_runner_failures import _study
from pathlib import Path
run_study(_study(Path({tmp!r})), trials=4, out={out!r}, jobs=2, progress=False)
"""


def test_a_script_without_main_guard_names_the_guard(tmp_path):
    script = tmp_path / "no_guard.py"
    script.write_text(SCRIPT_WITHOUT_GUARD.format(root=str(ROOT), tests=str(ROOT / "tests"),
                                                  tmp=str(tmp_path), out=str(tmp_path / "o")))
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert proc.returncode == 1
    # the error line, not the last one: multiprocessing's resource tracker may warn after it
    errors = [line for line in proc.stderr.splitlines()
              if line.startswith("studies.trial_failures.WorkerPoolBroken")]
    assert len(errors) == 1
    last = errors[0]
    assert last.startswith("studies.trial_failures.WorkerPoolBroken: the worker pool broke, "
                           "so 4 of 4 trials did not finish")
    assert 'without an `if __name__ == "__main__":` guard' in last
    assert last.endswith(f"0 finished trials are saved under {tmp_path / 'o' / 'trials'} and "
                         "a rerun resumes from them")
    # the workers print why they died (multiprocessing's RuntimeError; under load a worker
    # the parent has already shut down may die of another error, without that text); the
    # parent adds one traceback, not one per pending trial (4 here)
    assert proc.stderr.count("BrokenProcessPool") == 0
    workers = 2
    assert (1 + proc.stderr.count("bootstrapping phase") <= proc.stderr.count("in run_study")
            <= 1 + workers)


@pytest.mark.parametrize("jobs", [1, 2])
def test_multi_line_errors_give_a_one_line_message_and_keep_the_full_text(tmp_path, jobs):
    draws = _draws(5)
    study = _study(tmp_path, fail_draws=[round(draws[1], 12), round(draws[4], 12)])
    with pytest.raises(TrialsFailed) as info:
        run_study(study, trials=5, out=tmp_path, jobs=jobs, progress=False)
    message = str(info.value)
    assert "\n" not in message
    assert message == (f"2 of 5 trials failed (a trial 1: ValueError: bad draw {draws[1]:.3f}; "
                       f"a trial 4: ValueError: bad draw {draws[4]:.3f}); no new summary is "
                       f"written (a summary.json already there is an earlier run's); 3 "
                       f"finished trials are saved under {tmp_path / 'trials'} and a rerun "
                       "resumes from them")
    full = [(m, t, str(e)) for m, t, e in info.value.failures]
    assert full == [("a", t, f"bad draw {draws[t]:.3f}\nsecond line of the message\nthird line")
                    for t in (1, 4)]
    # the first failure's own traceback stays chained, with its full message
    assert str(info.value.__cause__) == full[0][2]
    assert _saved(tmp_path) == ["0000.json", "0002.json", "0003.json"]


class _FakeClient:
    """Stands in for distributed.Client: records connection and closing."""

    events: list = []

    def __init__(self, address):
        self.events.append(("connect", address))

    def close(self):
        self.events.append(("close",))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def test_the_dask_client_is_closed_when_the_run_fails_before_submitting(tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    tqdm = pytest.importorskip("tqdm")
    monkeypatch.setattr(distributed, "Client", _FakeClient)
    monkeypatch.setattr(_FakeClient, "events", [])

    def no_terminal(*args, **kwargs):
        raise OSError(errno.EBADF, "Bad file descriptor")   # e.g. stderr closed

    monkeypatch.setattr(tqdm, "tqdm", no_terminal)
    with pytest.raises(OSError, match="Bad file descriptor"):
        run_study(_study(tmp_path), trials=2, out=tmp_path / "o", scheduler="tcp://fake:1",
                  progress=True)
    assert _FakeClient.events == [("connect", "tcp://fake:1"), ("close",)]


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_trial_that_cannot_be_written_stops_no_other(tmp_path, monkeypatch, jobs):
    study = _study(tmp_path)
    write = runner.write_json
    bad = tmp_path / "o" / "trials" / "a" / "0002.json"

    def disk_full_for_trial_2(path, data):
        if path == bad:
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        write(path, data)

    monkeypatch.setattr(runner, "write_json", disk_full_for_trial_2)
    with pytest.raises(TrialsFailed) as info:
        run_study(study, trials=5, out=tmp_path / "o", jobs=jobs, progress=False)
    assert str(info.value) == (
        f"1 finished trial could not be saved (a trial 2: {bad}: OSError: [Errno 28] No space "
        f"left on device: '{bad}'); no new summary is written (a summary.json already "
        f"there is an earlier run's); 4 finished trials are saved under "
        f"{tmp_path / 'o' / 'trials'} and a rerun resumes from them")
    assert [(m, t, p, e.errno) for m, t, p, e in info.value.unsaved] == [("a", 2, bad, 28)]
    assert [(m, t) for m, t, _ in info.value.failures] == [("a", 2)]
    assert _saved(tmp_path / "o") == ["0000.json", "0001.json", "0003.json", "0004.json"]
    assert not (tmp_path / "o" / "summary.json").exists()

    monkeypatch.setattr(runner, "write_json", write)
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "o" / "trials" / "a").glob("*")}
    resumed = run_study(study, trials=5, out=tmp_path / "o", jobs=jobs, progress=False)
    assert all(p.stat().st_mtime_ns == mtime for p, mtime in stamps.items())
    assert _values(resumed) == _draws(5)
    assert json.loads(bad.read_text())["metrics"]["x"] == _draws(5)[2]


def test_trials_must_be_a_whole_number(tmp_path):
    from studies.runner import run_study

    for bad in (2.5, "3", 0, True):
        with pytest.raises(ValueError, match="trials: must be an integer >= 1"):
            run_study("lqr", methods=["mb_correct"], trials=bad, out=tmp_path / "x", jobs=1,
                      progress=False)
    assert not (tmp_path / "x").exists()
