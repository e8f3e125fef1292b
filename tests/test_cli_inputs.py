"""User input of `mfal study`, `mfal reproduce` and `mfal solve`: spaces in --methods,
channel sets in any order, --out naming a file, solve's defaults and refused weights."""

import dataclasses
import json

import pytest

from studies import sensors
from studies.cli import main
from studies.runner import Study, run_study


def _one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ")
    return lines[0]


# 1. --methods: spaces around the names, empty names

def _study_methods(study: str, methods: str, out, capsys) -> list[str]:
    """Run ``mfal study`` for one trial with ``--methods methods``; the summary's methods."""
    assert main(["study", study, "--trials", "1", "--methods", methods, "--out", str(out),
                 "--quiet", "--jobs", "1"]) == 0
    capsys.readouterr()
    return sorted(json.loads((out / "summary.json").read_text())["methods"])


def test_spaces_around_method_names_are_dropped(tmp_path, capsys):
    assert _study_methods("lqr", " mb_correct , mb_incorrect ", tmp_path / "s",
                          capsys) == ["mb_correct", "mb_incorrect"]


@pytest.mark.parametrize("methods", ["mb_correct,,mb_incorrect", "mb_correct,", ",mb_correct",
                                     "mb_correct, ,mb_incorrect"])
def test_an_empty_method_name_names_the_option(tmp_path, capsys, methods):
    out = tmp_path / "s"
    assert main(["study", "lqr", "--methods", methods, "--out", str(out), "--quiet"]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert line.startswith(f"error: --methods: an empty method name in {methods!r}")
    assert not out.exists()


# 2. sensors: a channel set in any order, with spaces, is the study's own name

@pytest.mark.parametrize("given, name", [("u2+u1", "u1+u2"), (" u3 + u1 ", "u1+u3"),
                                         ("u3+u1+u2", "u1+u2+u3"), ("u2", "u2"),
                                         ("u1+u4", "u1+u4"), ("u1+", "u1+")])
def test_sensor_method_names_are_canonical(given, name):
    assert sensors.method_name(given) == name


def test_a_channel_named_twice_in_one_set_is_refused_as_such():
    with pytest.raises(ValueError, match=r"^methods: 'u1\+u1' names u1 more than once"):
        sensors.method_name("u1+u1")


def _fake_trial(settings, rng):
    return {"metrics": {"weight_error": float(rng.random())}}


@pytest.fixture
def fast_sensors(monkeypatch):
    """The registered sensors study with instant methods of the same names (no table)."""
    fast = dataclasses.replace(sensors.STUDY, table=None, figures=None,
                               methods={m: _fake_trial for m in sensors.COMBINATIONS})
    monkeypatch.setattr(sensors, "STUDY", fast)
    return fast


def test_cli_accepts_channels_in_any_order_and_stores_the_study_names(tmp_path, capsys,
                                                                       fast_sensors):
    out = tmp_path / "s"
    assert _study_methods("sensors", "u2+u1, u3 + u2 + u1", out,
                          capsys) == ["u1+u2", "u1+u2+u3"]
    assert sorted(p.name for p in (out / "trials").iterdir()) == ["u1+u2", "u1+u2+u3"]


def test_one_channel_set_in_two_orders_is_given_twice(tmp_path):
    with pytest.raises(ValueError, match=r"^methods: u1\+u2 \(u2\+u1 is u1\+u2\) given more "
                                         r"than once"):
        run_study("sensors", methods=["u1+u2", "u2+u1"], trials=1, out=tmp_path / "s",
                  progress=False)
    assert not (tmp_path / "s").exists()


def test_an_unknown_channel_set_is_named_as_given(tmp_path, capsys):
    assert main(["study", "sensors", "--methods", "u2+u1,u4+u1", "--out", str(tmp_path / "s"),
                 "--quiet"]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "methods: unknown for study 'sensors': u4+u1; known: u1, u2, u3, u1+u2" in line


def test_other_studies_match_names_exactly(tmp_path):
    study = Study(name="plain", settings={}, methods={"a+b": _fake_trial},
                  default_methods=("a+b",))
    with pytest.raises(ValueError, match=r"^methods: unknown for study 'plain': b\+a"):
        run_study(study, methods=["b+a"], trials=1, out=tmp_path / "s", progress=False)


# 3. --out naming an existing file

def test_study_out_that_is_a_file_says_so(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["study", "lqr", "--trials", "1", "--methods", "mb_correct",
                 "--out", str(afile), "--quiet"]) == 2
    assert _one_error_line(capsys.readouterr().err) == (
        f"error: out: {str(afile)!r} is a file, not a folder")
    assert afile.read_text() == "x"


def test_reproduce_out_that_is_a_file_says_so(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["reproduce", "--quick", "--out", str(afile)]) == 2
    assert _one_error_line(capsys.readouterr().err) == (
        f"error: out: {str(afile)!r} is a file, not a folder")


def test_out_below_a_file_still_gives_the_os_reason(tmp_path):
    (tmp_path / "afile").write_text("")
    with pytest.raises(ValueError, match=r"^out: cannot use .* as the output folder \(.*"):
        run_study("lqr", methods=["mb_correct"], trials=1, out=tmp_path / "afile" / "sub",
                  progress=False)


# 4. solve: the defaults in --help; a point-mass start at the target

def test_solve_help_shows_every_default(capsys):
    with pytest.raises(SystemExit) as info:
        main(["solve", "--help"])
    assert info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps the help
    for default in ("(default: 0.6 0.02 0.38; point mass: 0.8 0.2)", "[deg]",
                    "position [m], target 0 (default: 0.0)", "(default: ilqg)",
                    "control step [s] (default: 0.02)", "control steps N (default: 25)",
                    "(default: no plot)"):
        assert default in text, default


def test_point_mass_at_the_target_says_the_start_is_the_optimum(capsys):
    assert main(["solve", "point-mass"]) == 0
    out = capsys.readouterr().out
    notes = [line for line in out.splitlines() if line.startswith("note:")]
    assert len(notes) == 1 and "already the optimum" in notes[0] and "--q0" in notes[0]
    assert "cost = 0\n" in out


def test_point_mass_away_from_the_target_has_no_note(capsys):
    assert main(["solve", "point-mass", "--q0", "1"]) == 0
    assert "note:" not in capsys.readouterr().out


# 5. solve: weights must be finite, >= 0 and not all zero

@pytest.mark.parametrize("weights, message", [
    (["0.5", "-0.1", "0.6"], "--weights: each must be finite and >= 0"),
    (["0.5", "nan", "0.5"], "--weights: each must be finite and >= 0"),
    (["inf", "0.1", "0.5"], "--weights: each must be finite and >= 0"),
    (["0", "0", "-0"], "--weights: all zero"),
])
def test_solve_refuses_bad_weights(capsys, weights, message):
    assert main(["solve", "wrist", "--weights", *weights]) == 2
    captured = capsys.readouterr()
    assert message in _one_error_line(captured.err)
    assert captured.out == ""  # refused before the solve


def test_solve_names_the_bad_weight(capsys):
    assert main(["solve", "point-mass", "--weights", "0.8", "-0.2"]) == 2
    assert _one_error_line(capsys.readouterr().err).endswith("got -0.2")


def test_solve_accepts_a_zero_weight(capsys):
    assert main(["solve", "point-mass", "--q0", "1", "--weights", "1", "0"]) == 0
    assert "w = 0\n" in capsys.readouterr().out


def test_run_study_refuses_an_empty_method_name_itself(tmp_path):
    """The library's own check, for Python callers (the CLI stops such names first)."""
    with pytest.raises(ValueError, match=r"^methods: an empty method name in \['', 'x'\]"):
        run_study("lqr", methods=["", "x"], trials=1, out=tmp_path / "s", progress=False)
    assert not (tmp_path / "s").exists()


# 6. solve: joint starts the models do not describe

@pytest.mark.parametrize("plant, q0, message", [
    ("wrist", "1000", "--q0: 1000 deg is outside [-90, 90] deg (a human wrist moves within "
                      "about -70 to +80 deg)"),
    ("maccepa", "-95", "--q0: -95 deg is outside [-90, 90] deg (MACCEPA's equilibrium servo "
                       "starts at q0 and reaches ±90 deg)"),
    ("wrist", "nan", "--q0: must be a finite angle in degrees, got nan")])
def test_solve_refuses_joint_starts_outside_the_models_range(capsys, plant, q0, message):
    assert main(["solve", plant, "--q0", q0]) == 2
    assert _one_error_line(capsys.readouterr().err) == f"error: {message}"


def test_solve_accepts_the_edge_of_the_range(capsys):
    assert main(["solve", "wrist", "--q0", "-90"]) == 0
    assert "q(T) = 29." in capsys.readouterr().out  # reaches the 30 deg target from there
