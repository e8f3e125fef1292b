"""Argument errors of `mfal study` / `mfal reproduce` and `run_study`: one line, exit 2."""

import os
import stat

import pytest

from studies.cli import main
from studies.runner import run_study, write_json


def _one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ")
    return lines[0]


@pytest.mark.parametrize("extra, message", [
    (["--seed", "-1"], "seed: must be an integer >= 0, got -1"),
    (["--jobs", "0"], "jobs: must be an integer >= 1, got 0"),
    (["--jobs", "-1"], "jobs: must be an integer >= 1, got -1"),
])
def test_bad_seed_or_jobs_exits_2_before_study_json(tmp_path, capsys, extra, message):
    out = tmp_path / "out"
    assert main(["study", "lqr", "--out", str(out), *extra]) == 2
    assert message in _one_error_line(capsys.readouterr().err)
    assert not (out / "study.json").exists()


@pytest.mark.parametrize("kwargs, field", [({"jobs": -1}, "jobs"), ({"jobs": 0}, "jobs"),
                                           ({"jobs": 2.5}, "jobs"), ({"seed": -3}, "seed"),
                                           ({"seed": 1.5}, "seed"), ({"seed": "7"}, "seed"),
                                           ({"seed": True}, "seed")])
def test_run_study_rejects_bad_seed_and_jobs(tmp_path, kwargs, field):
    with pytest.raises(ValueError, match=f"^{field}: must be an integer"):
        run_study("lqr", trials=1, out=tmp_path, progress=False, **kwargs)
    assert not (tmp_path / "study.json").exists()


def test_unreachable_scheduler_is_one_line_naming_scheduler(tmp_path, capsys, monkeypatch):
    calls = []

    def refuse(address, *args, **kwargs):
        calls.append(address)
        raise OSError(f"Timed out trying to connect to {address} after 30 s")

    distributed = pytest.importorskip("distributed")
    monkeypatch.setattr(distributed, "Client", refuse)
    address = "tcp://127.0.0.1:1"
    with pytest.raises(ValueError, match=f"^scheduler: cannot connect to {address}: Timed out"):
        run_study("lqr", trials=1, out=tmp_path / "a", scheduler=address, progress=False)
    assert main(["study", "lqr", "--trials", "1", "--out", str(tmp_path / "b"),
                 "--scheduler", address]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert line == (f"error: scheduler: cannot connect to {address}: "
                    f"Timed out trying to connect to {address} after 30 s")
    assert calls == [address, address]
    # connected before anything is written: no output folder to clean up
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_reproduce_into_a_folder_holding_another_seed_exits_2(tmp_path, capsys):
    # reproduce lays its studies out as OUT/<study>; lqr is the first one it runs
    assert main(["study", "lqr", "--trials", "1", "--methods", "mb_correct", "--seed", "1",
                 "--out", str(tmp_path / "lqr"), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["reproduce", "--quick", "--out", str(tmp_path)]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert line == (f"error: out: {tmp_path / 'lqr'} holds a study with other settings or "
                    "seed (seed: 1 there, 0 here); choose another --out or delete it")
    assert not (tmp_path / "report.md").exists()


@pytest.mark.parametrize("option, value, message", [
    ("--seed", "-1", "seed: must be an integer >= 0, got -1"),
    ("--jobs", "0", "jobs: must be an integer >= 1, got 0"),
])
def test_reproduce_with_a_bad_count_exits_2_and_writes_nothing(tmp_path, capsys, option, value,
                                                               message):
    out = tmp_path / "results"
    assert main(["reproduce", "--quick", option, value, "--out", str(out)]) == 2
    assert message in _one_error_line(capsys.readouterr().err)
    assert not out.exists()  # checked before the folder was made


def test_an_empty_method_name_is_named_as_such(tmp_path, capsys):
    assert main(["study", "lqr", "--methods", ",", "--out", str(tmp_path / "s")]) == 2
    assert "--methods: an empty method name in ','" in _one_error_line(
        capsys.readouterr().err)
    assert not (tmp_path / "s").exists()


def test_write_json_respects_the_umask(tmp_path):
    umask = os.umask(0o022)
    os.umask(umask)
    path = tmp_path / "sub" / "x.json"
    write_json(path, {"a": 1})
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask
    assert path.read_text() == '{\n "a": 1\n}'
    assert [p.name for p in path.parent.iterdir()] == ["x.json"]   # no temporary file left
