"""Running studies as a user does: options refused by name, corrupt files, Ctrl-C."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from studies.cli import main
from studies.runner import STUDIES, Study, run_study

ROOT = Path(__file__).resolve().parents[1]


def _draw(settings, rng):
    time.sleep(settings["sleep"])
    return {"metrics": {"weight_error": float(rng.random())}}


USER = Study(name="user", settings={"true_weights": [0.5, 0.03, 0.47], "sleep": 0.0},
             methods={"a": _draw, "b": _draw}, default_methods=("a", "b"),
             table=lambda s: f"user {s['trials']}\n")
STUDIES["user"] = "test_study_inputs:USER"
POOLED = Study(name="pooled", settings={"sleep": 1.0}, methods={"a": _draw, "b": _draw},
               default_methods=("a", "b"))  # unregistered: sent whole to the workers


def run(tmp_path, **kw):
    return run_study("user", **{"trials": 2, "out": tmp_path / "s", "jobs": 1,
                                "progress": False, **kw})


@pytest.mark.parametrize("methods, message", [
    (["a", "a"], "methods: a given more than once"),
    ([], "methods: none given"),
])
def test_methods_repeated_or_none(tmp_path, methods, message):
    with pytest.raises(ValueError, match=message):
        run(tmp_path, methods=methods)


@pytest.mark.parametrize("option", ["--methods=", "--out="])
def test_cli_refuses_an_empty_option(tmp_path, option, capsys):
    assert main(["study", "lqr", "--trials", "1", option]) == 2
    assert f"{option[:-1]}: empty" in capsys.readouterr().err


def test_out_that_is_a_file(tmp_path):
    (tmp_path / "afile").write_text("")
    with pytest.raises(ValueError, match="out: .*afile' is a file, not a folder"):
        run(tmp_path, out=tmp_path / "afile")


@pytest.mark.parametrize("content", ["", '{"method": "a", "trial": 1}'])
def test_a_corrupt_trial_file_is_named_with_the_remedy(tmp_path, content):
    run(tmp_path)
    bad = tmp_path / "s" / "trials" / "a" / "0001.json"
    bad.write_text(content)
    with pytest.raises(ValueError, match=r"0001.json: not a valid record .*delete it"):
        run(tmp_path)
    bad.unlink()
    assert len(run(tmp_path)["methods"]["a"]["weight_error"]["values"]) == 2


def test_true_weights_that_differ_by_scale_are_one_study(tmp_path):
    first = run(tmp_path, settings={"true_weights": [0.5, 0.03, 0.47]})
    again = run(tmp_path, settings={"true_weights": [5, 0.3, 4.7]})  # no "other settings"
    assert again["settings"]["true_weights"] == [0.5, 0.03, 0.47] == first["settings"][
        "true_weights"]


def test_infinite_true_weights_are_reported_as_given(tmp_path):
    with pytest.raises(ValueError, match=r"got \[inf, 1.0, 1.0\]"):
        run(tmp_path, settings={"true_weights": [float("inf"), 1, 1]})


def test_bad_plot_paths_are_refused_before_the_solve(tmp_path, capsys):
    assert main(["solve", "point-mass", "--plot", str(tmp_path / "plot")]) == 2
    assert "needs a figure suffix" in capsys.readouterr().err
    assert main(["solve", "point-mass", "--plot", str(tmp_path / "no" / "p.png")]) == 2
    assert "does not exist" in capsys.readouterr().err


def _saved_trials(out: Path) -> list[Path]:
    """The finished trial files: ``0007.json``, not a ``.tmp-*.json`` being written (which
    pathlib's ``*`` matches too; counting one made a run look two trials in after one)."""
    return sorted(out.glob("trials/*/[0-9]*.json"))


def _start_after_two_trials(tmp_path, code: str, out: Path) -> subprocess.Popen:
    """Run ``code`` as a script; return once two of its trials are saved under ``out``."""
    script = tmp_path / "run.py"
    script.write_text(code)
    proc = subprocess.Popen([sys.executable, str(script)], cwd=ROOT)
    t0 = time.time()
    while len(_saved_trials(out)) < 2:
        assert time.time() - t0 < 60 and proc.poll() is None
        time.sleep(0.05)
    return proc


def test_sigint_to_the_parent_stops_a_pooled_run_at_once_and_only_its_workers(tmp_path):
    out = tmp_path / "s"
    # the child also runs a process of its own, which the interrupt must leave alone
    code = (f"import signal, sys, time; sys.path[:0] = [{str(ROOT / 'tests')!r}, "
            f"{str(ROOT)!r}]\n"
            "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "import multiprocessing as mp\n"
            "from studies.runner import run_study\n"
            "import test_study_inputs\n"
            "if __name__ == '__main__':\n"
            "    mine = mp.get_context('spawn').Process(target=time.sleep, args=(60,))\n"
            "    mine.start()\n"
            "    try:\n"
            f"        run_study('user', trials=40, out={str(out)!r}, jobs=2, progress=False,\n"
            "                  settings={'sleep': 1.0})\n"
            "    except KeyboardInterrupt:\n"
            "        mine.join(timeout=1.0)  # a terminated process would be gone by now\n"
            "        alive = mine.is_alive()\n"
            "        mine.terminate()\n"
            "        sys.exit(130 if alive else 3)\n")
    proc = _start_after_two_trials(tmp_path, code, out)
    os.kill(proc.pid, signal.SIGINT)
    t_kill = time.time()
    assert proc.wait(timeout=60) == 130  # 3: the child's own process was terminated too
    assert time.time() - t_kill < 10  # the other 78 trials would take 39 s on two workers
    done = len(_saved_trials(out))
    assert 2 <= done < 30
    for path in _saved_trials(out):
        assert "metrics" in json.loads(path.read_text())


def _pool_workers(parent: int) -> set[int]:
    """Live spawn workers whose parent is ``parent`` (from /proc)."""
    found = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmd = (stat.parent / "cmdline").read_bytes()
        except OSError:  # gone meanwhile
            continue
        if int(fields[1]) == parent and fields[0] != "Z" and b"spawn_main" in cmd:
            found.add(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_sigkill_to_the_parent_leaves_no_pool_workers(tmp_path):
    out = tmp_path / "s"
    code = (f"import sys; sys.path[:0] = [{str(ROOT / 'tests')!r}, {str(ROOT)!r}]\n"
            "from studies.runner import run_study\n"
            "import test_study_inputs\n"
            "if __name__ == '__main__':\n"
            f"    run_study('user', trials=40, out={str(out)!r}, jobs=2, progress=False,\n"
            "              settings={'sleep': 1.0})\n")
    proc = _start_after_two_trials(tmp_path, code, out)
    workers = _pool_workers(proc.pid)
    assert len(workers) == 2
    proc.kill()
    proc.wait(timeout=10)
    t_kill = time.time()
    while any(map(_alive, workers)) and time.time() - t_kill < 10:
        time.sleep(0.05)
    left = [pid for pid in workers if _alive(pid)]
    for pid in left:  # do not leak them into the rest of the run
        os.kill(pid, signal.SIGKILL)
    assert not left


def test_a_folder_from_before_the_rounding_resumes(tmp_path):
    third = 1 / 3  # stored unrounded by the runner before the 12-digit rounding
    out = tmp_path / "s"
    out.mkdir()
    (out / "study.json").write_text(json.dumps(
        {"study": "user", "seed": 0, "settings": {**USER.settings,
                                                  "true_weights": [third] * 3}}))
    summary = run(tmp_path, settings={"true_weights": [1, 1, 1]})
    assert summary["settings"]["true_weights"] == [third] * 3


def test_the_weight_error_curve_ends_at_the_reported_estimate():
    from mfal.mwal import mwal
    from studies.runner import mwal_record

    w_true = np.array([0.5, 0.2, 0.3])
    result = mwal(lambda w: w - w_true, np.zeros(3), max_iterations=5, true_weights=w_true)
    metrics, curves = mwal_record(result, w_true)
    assert len(curves["weight_error"]) == len(result.history["weight_error"]) + 1
    assert curves["weight_error"][-1] == metrics["weight_error"]


def test_report_tables_sit_under_their_section(tmp_path):
    from studies.report import write_report

    text = write_report(tmp_path, [("wrist study", "# Wrist study\n\n| a |\n", [])]).read_text()
    assert "## wrist study\n\n### Wrist study\n" in text and "\n# Wrist" not in text


def test_a_partial_override_keeps_the_dicts_other_defaults():
    """A reviewer's cases: {"model_free": {"ridge": 1e-3}} fell back to the Laplacian basis
    (KeyError 'n_eigenvectors' in every trial), {"mwal": {"max_iterations": 3}} dropped the
    LQR study's ranges (KeyError 'ranges')."""
    from studies import lqr, wrist
    from studies.runner import merge_settings

    s = merge_settings(wrist.SETTINGS, {"model_free": {"ridge": 1e-3},
                                        "model_free_plan": {"mwal": {"max_log_step": 0.5}}})
    assert s["model_free"] == {**wrist.SETTINGS["model_free"], "ridge": 1e-3}
    assert s["model_free_plan"] == {**wrist.SETTINGS["model_free_plan"],
                                    "mwal": {"max_log_step": 0.5}}
    assert s["mwal"] == wrist.SETTINGS["mwal"] and wrist.SETTINGS["model_free"]["ridge"] == 1e-2
    s = merge_settings(lqr.SETTINGS, {"mwal": {"max_iterations": 3}})
    assert s["mwal"] == {**lqr.SETTINGS["mwal"], "max_iterations": 3}
    # another basis brings its own options: the dict is replaced, not merged
    other = {"basis": "laplacian", "n_eigenvectors": 20}
    assert merge_settings(wrist.SETTINGS, {"model_free": other})["model_free"] == other
    with pytest.raises(ValueError, match=r"settings: unknown key\(s\) \['horizn'\]"):
        merge_settings(lqr.SETTINGS, {"horizn": 3})
    with pytest.raises(ValueError, match=r"mwal.tol: must be finite, got inf"):
        merge_settings(lqr.SETTINGS, {"mwal": {"tol": float("inf")}})


def test_a_partial_override_runs(tmp_path):
    from studies import lqr

    summary = run_study("lqr", methods=["mb_correct"], trials=1, jobs=1, out=tmp_path,
                        progress=False, settings={"mwal": {"max_iterations": 3}})
    assert summary["methods"]["mb_correct"]["iterations"]["mean"] <= 3
    assert summary["settings"]["mwal"]["ranges"] == lqr.SETTINGS["mwal"]["ranges"]


def test_numbers_and_lists_stand_for_each_other_and_a_bool_for_an_option_string():
    """A reviewer's false refusals: a grid count per dimension where the default is one
    count, second_order False where the default is "rhs", a NaN inside an array."""
    from studies import sensors, wrist
    from studies.runner import merge_settings

    s = merge_settings(wrist.SETTINGS, {"model_free": {"points": [6, 5]},
                                        "maccepa_solver_options": {"ilqg": {"second_order":
                                                                            False}}})
    assert s["model_free"]["points"] == [6, 5]
    assert s["maccepa_solver_options"]["ilqg"]["second_order"] is False
    assert merge_settings(sensors.SETTINGS, {"model_free": {"points": 10}})["model_free"][
        "points"] == 10
    with pytest.raises(ValueError, match=r"starts_deg: must be finite, got \[nan, 0.0\]"):
        merge_settings(wrist.SETTINGS, {"starts_deg": np.array([np.nan, 0.0])})
    # naming the basis switches it, and the dict is the override's alone
    lap = {"basis": "laplacian", "n_eigenvectors": 60, "k": 10}
    assert merge_settings(wrist.SETTINGS, {"model_free": lap})["model_free"] == lap


@pytest.mark.parametrize("study, settings, message", [
    ("wrist", {"mwal": {"max_iter": 5}}, r"mwal: unknown option\(s\) \['max_iter'\]"),
    ("lqr", {"mwal": {"max_iter": 5}}, r"mwal: unknown option\(s\) \['max_iter'\]"),
    ("wrist", {"model_free_plan": {"mwal": {"tolerance": 1}}},
     r"model_free_plan.mwal: unknown option\(s\) \['tolerance'\]"),
    ("wrist", {"model_free": {"ridgee": 1}},
     r"model_free: unknown option\(s\) \['ridgee'\] for the quadratic_grid basis"),
    ("wrist", {"model_free_plan": {"plan_warm_iter": 1}},
     r"model_free_plan: unknown option\(s\) \['plan_warm_iter'\]"),
    ("wrist", {"model_free_laplacian": {"kk": 1}},
     r"model_free_laplacian: unknown option\(s\) \['kk'\] for the laplacian basis"),
    ("sensors", {"model_free": {"pointz": 3}}, r"model_free: unknown option\(s\) \['pointz'\]"),
    ("sensors", {"mwal": {"cycle": 1}}, r"mwal: unknown option\(s\) \['cycle'\]"),
])
def test_misspelt_nested_options_are_refused_before_any_trial(tmp_path, study, settings,
                                                               message):
    """Options passed on as keyword arguments (MWAL's, the model-free oracle's) used to fail
    every learning trial with a TypeError, after the trials that do not learn had run."""
    with pytest.raises(ValueError, match=message):
        run_study(study, trials=1, jobs=1, out=tmp_path / "out", progress=False,
                  settings=settings)
    assert not (tmp_path / "out").exists()
