"""The `mfal` command: solve with a plot, clear errors, study wiring."""

import re

import numpy as np
import pytest

from models import maccepa, wrist
from ocp import OCP, hitting_basis, solve_dms
from studies.cli import main


def _printed(out):
    """The printed cost and q(T) [deg]."""
    return (float(re.search(r"cost = (-?[\d.e+-]+)", out).group(1)),
            float(re.search(r"q\(T\) = (-?[\d.]+) deg", out).group(1)))


def _dms(plant, q0_deg):
    """The CLI's default problem, built here, solved by DMS: its cost and q(T) [deg]."""
    q0 = np.deg2rad(q0_deg)
    x0 = [q0, 0.0] if plant.nx == 2 else [q0, 0.0, q0, 0.0, 0.0, 0.0]
    result = solve_dms(OCP(plant, hitting_basis(), [0.6, 0.02, 0.38], x0, 0.02, 25))
    assert result.success
    return result.cost, np.rad2deg(result.x[-1, 0])


def test_solve_prints_summary_and_draws_plot(tmp_path, capsys):
    plot = tmp_path / "wrist.png"
    assert main(["solve", "wrist", "--solver", "dms", "--q0", "-10", "--plot", str(plot)]) == 0
    out = capsys.readouterr().out
    assert "Solve_Succeeded" in out and "accuracy" in out
    # the printed cost and q(T) are DMS's (-0.365256, 29.83 deg) to the print's rounding:
    # half a unit of the 6th digit and of the 2nd decimal
    cost, q_final = _printed(out)
    dms_cost, dms_q = _dms(wrist(), -10.0)
    assert abs(cost - dms_cost) <= 5.1e-7 and abs(q_final - dms_q) <= 0.005 + 1e-9
    assert plot.stat().st_size > 10_000


def test_solve_maccepa_with_ilqg_converges(capsys):
    assert main(["solve", "maccepa", "--q0", "0"]) == 0
    out = capsys.readouterr().out
    assert "success=True" in out
    # the plan hits the ball: q(T) within 1 deg of the 30 deg target, at the cost DMS reaches
    # (printed -0.289918; DMS's within 2.3e-10 relative and 1e-3 deg, measured)
    cost, q_final = _printed(out)
    assert abs(q_final - 30.0) < 1.0
    dms_cost, dms_q = _dms(maccepa(), 0.0)
    assert abs(cost - dms_cost) <= 5.1e-7 and abs(q_final - dms_q) < 0.01


def test_solve_rejects_wrong_number_of_weights(capsys):
    assert main(["solve", "wrist", "--weights", "0.5", "0.5"]) == 2
    assert "error: --weights: basis 'hitting' has 3 features" in capsys.readouterr().err


def test_unknown_plant_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as info:
        main(["solve", "robot"])
    assert info.value.code == 2
    assert "mfal solve: error: argument plant: invalid choice: 'robot'" in capsys.readouterr().err


@pytest.mark.parametrize("extra, message", [(["--trials", "0"], "trials: must be an integer >= 1"),
                                            (["--true-weights", "1", "nan", "1"], "true_weights"),
                                            (["--methods", "mf,nope"], "methods: unknown")])
def test_study_arguments_are_checked_with_a_clear_error(tmp_path, capsys, extra, message):
    assert main(["study", "wrist", "--out", str(tmp_path / "out"), "--quiet", *extra]) == 2
    assert message in capsys.readouterr().err
