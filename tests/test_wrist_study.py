"""The wrist study's model-free methods end to end through the runner (few MWAL iterations)."""

import numpy as np
import pytest

from studies.runner import run_study
from studies.wrist import SETTINGS


@pytest.mark.parametrize("method, iterations", [("mf", 150), ("mf_laplacian", 4)])
def test_model_free_methods_learn_and_transfer(tmp_path, method, iterations):
    summary = run_study("wrist", methods=["exact", method], trials=1, seed=1, out=tmp_path,
                        jobs=1, progress=False,
                        settings={"mwal": {"max_iterations": iterations, "tol": 1e-6}})
    entry, exact = summary["methods"][method], summary["methods"]["exact"]
    w = np.array(entry["weights"]["mean"])
    assert w.shape == (3,) and np.all(w > 0) and abs(w.sum() - 1) < 1e-9
    assert np.max(np.abs(w - 1 / 3)) > 0.05            # MWAL moved off the uniform start
    assert entry["iterations"]["mean"] <= iterations
    # its learning curve is recorded per iteration (Fig. 3c)
    assert (tmp_path / "learning_curves.png").exists()
    for plant in ("human", "maccepa"):
        assert np.isfinite(entry[f"cost_{plant}"]["mean"])
        # no plan beats exact transfer under the true weights
        assert entry[f"cost_{plant}"]["mean"] >= exact[f"cost_{plant}"]["mean"] - 1e-6
    text = (tmp_path / "table.md").read_text()
    assert method in text
    # each MWAL method's runs on the simplex's edge; exact transfer runs no MWAL
    edge = f"{method} {int(entry['on_boundary']['mean'])} / 1"
    assert "simplex's edge" in text and edge in text and "exact 0" not in text


def test_study_default_basis_is_the_grid_and_the_laplacian_stays_available():
    assert SETTINGS["model_free"]["basis"] == "quadratic_grid"
    assert SETTINGS["model_free_laplacian"]["basis"] == "laplacian"


@pytest.mark.parametrize("study, bad, message", [
    ("wrist", {"auxiliary": {"samples": 600, "state_box": SETTINGS["auxiliary"]["state_box"],
                             "design": "sobbol"}}, "auxiliary.design: must be one of"),
    ("wrist", {"auxiliary": None}, "auxiliary: expected a dict"),
    ("lqr", {"design": "grid"}, "design: must be one of")])
def test_an_unknown_design_is_refused_before_anything_is_written(tmp_path, study, bad, message):
    with pytest.raises(ValueError, match=message):
        run_study(study, methods=["mb_correct"], trials=1, out=tmp_path / "s", jobs=1,
                  progress=False, settings=bad)
    assert not (tmp_path / "s").exists()


def test_an_auxiliary_override_without_a_design_keeps_the_studys():
    from studies.wrist import design
    assert design(SETTINGS) == "halton"
    assert design({"auxiliary": {"samples": 300, "state_box": [[-1, -1], [1, 1]]}}) == "halton"
    assert design({"auxiliary": {"design": "uniform"}}) == "uniform"
