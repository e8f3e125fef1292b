"""The study runner: seeds, resume after a killed run, summaries, bad arguments."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from studies.runner import Study, TrialsFailed, run_study, trial_seed, STUDIES

ROOT = Path(__file__).resolve().parents[1]


def _noisy(settings, rng):
    x = rng.normal(size=3)
    return {"metrics": {"weight_error": float(abs(x[0])), "weights": x.tolist()},
            "curves": {"J_MWAL": x.tolist()}}


TOY = Study(name="toy", settings={"true_weights": [1.0, 0.0], "scale": 1.0},
            methods={"a": _noisy, "b": _noisy}, default_methods=("a", "b"),
            table=lambda s: f"toy {s['trials']}\n")
STUDIES["toy"] = "test_runner:TOY"


def _flaky(settings, rng):
    x = rng.random()
    if round(x, 12) in settings["fail_draws"]:
        raise ValueError(f"bad draw {x:.3f}")
    return {"metrics": {"weight_error": x}}


def _no_table(summary):
    return ""


FLAKY = Study(name="flaky", settings={"fail_draws": []}, methods={"a": _flaky},
              default_methods=("a",), table=_no_table)  # unregistered: workers get it whole


def _strip_time(summary):
    s = json.loads(json.dumps(summary))
    for m in s["methods"].values():
        m.pop("wall_time_s", None)
    return s


def test_same_seed_same_summary_and_seeds_differ(tmp_path):
    a = run_study("toy", trials=5, seed=3, out=tmp_path / "a", jobs=1, progress=False)
    b = run_study("toy", trials=5, seed=3, out=tmp_path / "b", jobs=1, progress=False)
    c = run_study("toy", trials=5, seed=4, out=tmp_path / "c", jobs=1, progress=False)
    assert _strip_time(a) == _strip_time(b)
    assert _strip_time(a) != _strip_time(c)
    assert set(a["methods"]["a"]) == {"weight_error", "weights", "wall_time_s"}
    w = a["methods"]["a"]["weights"]
    assert len(w["mean"]) == 3 and len(w["values"]) == 5
    assert trial_seed(3, 0) != trial_seed(3, 1)
    assert (tmp_path / "a" / "table.md").read_text() == "toy 5\n"


def test_resume_redoes_no_finished_trial(tmp_path):
    run_study("toy", trials=3, seed=1, out=tmp_path, jobs=1, progress=False)
    first = {p: p.stat().st_mtime_ns for p in (tmp_path / "trials").glob("*/*.json")}
    full = run_study("toy", trials=6, seed=1, out=tmp_path, jobs=1, progress=False)
    for p, mtime in first.items():
        assert p.stat().st_mtime_ns == mtime
    fresh = run_study("toy", trials=6, seed=1, out=tmp_path / "fresh", jobs=1, progress=False)
    assert _strip_time(full) == _strip_time(fresh)


def test_other_settings_in_same_folder_refused(tmp_path):
    run_study("toy", trials=1, seed=1, out=tmp_path, jobs=1, progress=False)
    with pytest.raises(ValueError, match="other settings or seed"):
        run_study("toy", trials=1, seed=2, out=tmp_path, jobs=1, progress=False)
    with pytest.raises(ValueError, match="unknown for study"):
        run_study("toy", methods=["c"], trials=1, out=tmp_path / "x", progress=False)
    with pytest.raises(ValueError, match="unknown study"):
        run_study("nope", trials=1, out=tmp_path / "y", progress=False)


def test_process_pool_matches_in_process(tmp_path):
    settings = {"solver": "dms", "mwal": {"max_iterations": 50, "tol": 1e-9,
                                          "ranges": [3.0, 2.0]}}
    serial = run_study("lqr", methods=["mb_correct", "mf_poly"], trials=2, seed=0,
                       out=tmp_path / "s", jobs=1, settings=settings, progress=False)
    pooled = run_study("lqr", methods=["mb_correct", "mf_poly"], trials=2, seed=0,
                       out=tmp_path / "p", jobs=2, settings=settings, progress=False)
    assert _strip_time(serial) == _strip_time(pooled)


def test_killed_study_resumes_to_the_same_summary(tmp_path):
    """Kill a real `mfal study` process half-way, rerun it, compare with a clean run."""
    cmd = [sys.executable, "-m", "studies.cli", "study", "lqr", "--methods", "mf_laplacian_300",
           "--trials", "3", "--seed", "5", "--jobs", "1", "--quiet"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd + ["--out", str(tmp_path / "k")], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    trials = tmp_path / "k" / "trials" / "mf_laplacian_300"
    deadline = time.time() + 120
    # finished trials only: pathlib's * also matches a .tmp-*.json being written
    while time.time() < deadline and len(list(trials.glob("[0-9]*.json"))) < 1:
        assert proc.poll() is None, "the study process died on its own"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = {p.name: p.stat().st_mtime_ns for p in trials.glob("[0-9]*.json")}
    assert 1 <= len(done) < 3, "the run should have been killed half-way"
    assert not (tmp_path / "k" / "summary.json").exists()
    subprocess.run(cmd + ["--out", str(tmp_path / "k")], cwd=ROOT, env=env, check=True,
                   stdout=subprocess.DEVNULL)
    for name, mtime in done.items():
        assert (trials / name).stat().st_mtime_ns == mtime, f"{name} was redone"
    subprocess.run(cmd + ["--out", str(tmp_path / "c")], cwd=ROOT, env=env, check=True,
                   stdout=subprocess.DEVNULL)
    resumed = json.loads((tmp_path / "k" / "summary.json").read_text())
    clean = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert _strip_time(resumed) == _strip_time(clean)
    assert len(clean["methods"]["mf_laplacian_300"]["weight_error"]["values"]) == 3


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_failed_trial_keeps_the_others_and_a_rerun_retries_it(tmp_path, jobs):
    draws = [round(np.random.default_rng(trial_seed(0, t)).random(), 12) for t in range(5)]
    settings = {"fail_draws": [draws[2]]}
    expected = "1 of 5 trials failed.*a trial 2: ValueError: bad draw"
    with pytest.raises(TrialsFailed, match=expected) as info:
        run_study(FLAKY, trials=5, out=tmp_path, jobs=jobs, settings=settings, progress=False)
    assert [(m, t) for m, t, _ in info.value.failures] == [("a", 2)]
    saved = sorted(p.name for p in (tmp_path / "trials" / "a").glob("*.json"))
    assert saved == ["0000.json", "0001.json", "0003.json", "0004.json"]
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "trials" / "a").glob("*.json")}
    with pytest.raises(TrialsFailed, match="1 of 1 trials failed"):   # only trial 2 reruns
        run_study(FLAKY, trials=5, out=tmp_path, jobs=jobs, settings=settings, progress=False)
    assert all(p.stat().st_mtime_ns == m for p, m in stamps.items())


def test_a_folder_whose_every_trial_failed_takes_new_settings(tmp_path):
    """A reviewer's case: horizon 0 failed every trial, and the folder then refused the
    corrected settings although it held nothing to resume."""
    with pytest.raises(TrialsFailed, match="0 finished trials"):
        run_study(FLAKY, trials=1, seed=0, out=tmp_path, jobs=1, progress=False,
                  settings={"fail_draws": [round(_first_draw(0), 12)]})
    summary = run_study(FLAKY, trials=1, seed=0, out=tmp_path, jobs=1, progress=False)
    assert summary["settings"]["fail_draws"] == [] and len(summary["methods"]["a"]
                                                         ["weight_error"]["values"]) == 1
    assert not (tmp_path / "no_finished_trials").exists()
    # once a trial finished, other settings are refused as before
    with pytest.raises(ValueError, match="other settings or seed"):
        run_study(FLAKY, trials=1, seed=0, out=tmp_path, jobs=1, progress=False,
                  settings={"fail_draws": [0.5]})


def _first_draw(seed):
    return float(np.random.default_rng(trial_seed(seed, 0)).random())


def test_a_run_still_going_keeps_its_folder(tmp_path):
    """A reviewer's race: a second run with other settings rewrote study.json while the
    first, which had not finished a trial yet, went on writing trials under it.  Only a run
    that ended with nothing finished leaves the marker that lets other settings in."""
    run_study(FLAKY, trials=1, seed=0, out=tmp_path, jobs=1, progress=False)
    for f in (tmp_path / "trials").glob("*/*.json"):
        f.unlink()  # as a run that has started but finished nothing yet
    with pytest.raises(ValueError, match="other settings or seed"):
        run_study(FLAKY, trials=1, seed=0, out=tmp_path, jobs=1, progress=False,
                  settings={"fail_draws": [0.5]})
    # the marker beside a trial still being saved: refused too
    (tmp_path / "no_finished_trials").touch()
    (tmp_path / "trials" / "a" / "0000.json.tmp-1").write_text("{}")  # a trial being saved
    with pytest.raises(ValueError, match="other settings or seed"):
        run_study(FLAKY, trials=1, seed=0, out=tmp_path, jobs=1, progress=False,
                  settings={"fail_draws": [0.5]})
