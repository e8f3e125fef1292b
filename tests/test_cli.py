"""The `mfal` command: solve with a plot, clear errors, study wiring."""

import re

import pytest

from studies.cli import main


def test_solve_prints_summary_and_draws_plot(tmp_path, capsys):
    plot = tmp_path / "wrist.png"
    assert main(["solve", "wrist", "--solver", "dms", "--q0", "-10", "--plot", str(plot)]) == 0
    out = capsys.readouterr().out
    assert "Solve_Succeeded" in out and "accuracy" in out and "q(T) = 29.8" in out
    assert plot.stat().st_size > 10_000


def test_solve_maccepa_with_ilqg_converges(capsys):
    assert main(["solve", "maccepa", "--q0", "0"]) == 0
    out = capsys.readouterr().out
    assert "success=True" in out
    # the plan hits the ball: q(T) within 1 deg of the 30 deg target, at the cost DMS reaches
    q_final = float(re.search(r"q\(T\) = (-?[\d.]+) deg", out).group(1))
    assert abs(q_final - 30.0) < 1.0
    assert "cost = -0.289918" in out


def test_solve_rejects_wrong_number_of_weights(capsys):
    assert main(["solve", "wrist", "--weights", "0.5", "0.5"]) == 2
    assert "weights: basis 'hitting' has 3 features" in capsys.readouterr().err


def test_unknown_plant_is_an_argparse_error():
    with pytest.raises(SystemExit):
        main(["solve", "robot"])


@pytest.mark.parametrize("extra, message", [(["--trials", "0"], "trials: must be an integer >= 1"),
                                            (["--true-weights", "1", "nan", "1"], "true_weights"),
                                            (["--methods", "mf,nope"], "methods: unknown")])
def test_study_arguments_are_checked_with_a_clear_error(tmp_path, capsys, extra, message):
    assert main(["study", "wrist", "--out", str(tmp_path / "out"), "--quiet", *extra]) == 2
    assert message in capsys.readouterr().err
