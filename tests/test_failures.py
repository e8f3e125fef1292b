"""Failures are reported, not lost: MWAL on a failing oracle, runner resume after a kill."""

import json
import re

import numpy as np
import pytest

from mfal.mwal import mwal
from studies import lqr
from studies.runner import Study, load_trials, run_study, write_json


def test_mwal_reports_an_oracle_failure_on_the_first_call():
    result = mwal(lambda w: np.full(2, np.nan), [1.0, 2.0], max_iterations=10)
    assert result.status == "oracle_failed" and not result.converged
    assert "non-finite" in result.message
    assert result.history["weights"].shape == (0, 2) and result.history["J_MWAL"].shape == (0,)
    np.testing.assert_allclose(result.weights, [0.5, 0.5])


def test_mwal_reports_a_later_failure_and_keeps_the_evaluated_iterates():
    calls = []

    def oracle(w):
        calls.append(w)
        return np.array([1.0, 0.0]) if len(calls) < 3 else np.array([np.inf, 0.0])

    result = mwal(oracle, [0.0, 0.0], max_iterations=10, true_weights=[1, 1])
    assert result.status == "oracle_failed" and result.iterations == 3
    assert result.history["weights"].shape == (2, 2)
    assert result.history["weight_error"].shape == (2,)


@pytest.mark.parametrize("kw, message", [
    ({"eta": np.nan}, "eta: must be positive and finite, got nan"),
    ({"eta": -1.0}, "eta: must be positive and finite, got -1.0"),
    ({"tol": -1.0}, "tol: must be finite and >= 0, got -1.0"),
    ({"grow": 0.5}, "grow: must be finite and >= 1, got 0.5"),
    ({"shrink": 0.0}, "shrink: must be positive and finite, got 0.0"),
    ({"eta_max": 0.0}, "eta_max: must be positive and finite, got 0.0"),
    ({"true_weights": [1.0]}, "true_weights: expected 2 weights, got 1"),
    ({"true_weights": [-1.0, 2.0]}, "true_weights: need finite non-negative, not all zero"),
])
def test_mwal_rejects_bad_parameters_by_name(kw, message):
    # anchored: "tol" alone would also match "cycle_tol: ..."
    with pytest.raises(ValueError, match="^" + re.escape(message)):
        mwal(lambda w: w, [0.5, 0.5], **kw)


def _failing(settings, rng):
    return lqr.learn(settings, lambda w: np.full(2, np.nan))


def _constant(settings, rng):
    return {"metrics": {"x": float(rng.uniform())}, "curves": {}}


def test_a_study_records_an_oracle_failure_instead_of_crashing(tmp_path):
    study = Study("failing", lqr.SETTINGS, {"fail": _failing}, ("fail",))
    summary = run_study(study, trials=1, out=tmp_path, jobs=1, progress=False)
    metrics = summary["methods"]["fail"]
    assert metrics["oracle_failed"]["mean"] == 1.0 and metrics["value_error"]["mean"] is None


def test_an_unregistered_study_object_runs_its_own_methods(tmp_path):
    study = Study("lqr", {}, {"constant": _constant}, ("constant",))  # shadows a registered name
    summary = run_study(study, trials=2, out=tmp_path, jobs=1, progress=False)
    assert len(summary["methods"]["constant"]["x"]["values"]) == 2


def test_true_weights_are_normalised_so_equal_experts_get_equal_errors(tmp_path):
    study = Study("w", {"true_weights": [0.5, 0.5]}, {"constant": _constant}, ("constant",))
    summary = run_study(study, trials=1, out=tmp_path, jobs=1, progress=False,
                        settings={"true_weights": [2.0, 6.0]})
    assert summary["true_weights"] == [0.25, 0.75]
    with pytest.raises(ValueError, match="true_weights"):
        run_study(study, trials=1, out=tmp_path / "b", jobs=1, progress=False,
                  settings={"true_weights": [1.0, np.nan]})
    with pytest.raises(ValueError, match="true_weights: expected 2"):
        run_study(study, trials=1, out=tmp_path / "c", jobs=1, progress=False,
                  settings={"true_weights": [1.0, 1.0, 1.0]})


def test_resume_ignores_a_temporary_file_left_by_a_kill(tmp_path):
    study = Study("w", {}, {"constant": _constant}, ("constant",))
    first = run_study(study, trials=2, out=tmp_path, jobs=1, progress=False)
    (tmp_path / "trials" / "constant" / ".tmp-abc.json").write_text('{"trunc')  # a write cut short
    (tmp_path / "trials" / "constant" / "0001.json").unlink()
    again = run_study(study, trials=2, out=tmp_path, jobs=1, progress=False)
    assert (again["methods"]["constant"]["x"]["values"]
            == first["methods"]["constant"]["x"]["values"])
    assert len(load_trials(tmp_path)["constant"]) == 2


def test_write_json_leaves_no_temporary_file_on_error(tmp_path):
    with pytest.raises(TypeError):
        write_json(tmp_path / "a.json", {"x": object()})
    assert list(tmp_path.iterdir()) == []
    write_json(tmp_path / "b.json", {"x": 1})
    assert json.loads((tmp_path / "b.json").read_text()) == {"x": 1}
