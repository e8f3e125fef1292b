"""The wrist study's model-free methods end to end through the runner (few MWAL iterations)."""

import numpy as np
import pytest

from studies.runner import run_study
from mfal.model_based_check import RolloutDiverged
from studies.auxiliary import auxiliary_transitions
from studies.mf_setup import model_free_oracle
from studies.wrist import SETTINGS, basis_from, demonstrations, oracle_check, wrist


# measured at seed 1: mf 0.062 from w*, plans within 0.8 % (wrist) and 0.2 % (MACCEPA) of
# exact transfer's cost; mf_laplacian after 4 MWAL iterations 2.5 % and 0.9 %; mf_plan 0.017
# from w*, within 0.003 % and 0.03 %.  The bounds sit above the worst of the 50-trial study
# (mf 0.19, mf_plan 0.042), since another CPU's rounding can send MWAL down another path;
# mf_laplacian's 4 iterations are not a converged run, so only its transfer is bounded
@pytest.mark.parametrize("method, iterations, max_error, cost_gap", [
    ("mf", 150, 0.2, 0.03), ("mf_plan", 150, 0.05, 0.03), ("mf_laplacian", 4, None, 0.05)])
def test_model_free_methods_learn_and_transfer(tmp_path, method, iterations, max_error,
                                               cost_gap):
    summary = run_study("wrist", methods=["exact", method], trials=1, seed=1, out=tmp_path,
                        jobs=1, progress=False,
                        settings={"mwal": {"max_iterations": iterations, "tol": 1e-6}})
    entry, exact = summary["methods"][method], summary["methods"]["exact"]
    w = np.array(entry["weights"]["mean"])
    assert w.shape == (3,) and np.all(w > 0) and abs(w.sum() - 1) < 1e-9
    assert np.max(np.abs(w - 1 / 3)) > 0.05            # MWAL moved off the uniform start
    assert entry["iterations"]["mean"] <= iterations
    if max_error is not None:
        assert entry["weight_error"]["mean"] < max_error
    # its learning curve is recorded per iteration (Fig. 3c)
    assert (tmp_path / "learning_curves.png").exists()
    for plant in ("human", "maccepa"):
        assert np.isfinite(entry[f"cost_{plant}"]["mean"])
        # no plan beats exact transfer under the true weights
        cost, best = entry[f"cost_{plant}"]["mean"], exact[f"cost_{plant}"]["mean"]
        assert best - 1e-6 <= cost <= best + cost_gap * abs(best)
    text = (tmp_path / "table.md").read_text()
    assert method in text
    # issue 6's diagnostic at w*: the error splits into LSTDf's and its greedy policy's, and
    # that policy, rolled out on the true wrist, costs no less than the expert's plans
    signed, ev, gap = (np.array(entry[k]["mean"]) for k in (
        "value_error_features", "evaluation_error", "policy_gap"))
    np.testing.assert_allclose(signed, ev + gap, atol=1e-12)
    assert entry["value_error_true_weights"]["mean"] == pytest.approx(np.mean(np.abs(signed)))
    scales = basis_from(SETTINGS).scales
    assert np.dot(SETTINGS["true_weights"], gap * scales) > -1e-6
    assert "value error at w*" in text
    # the same error estimated from the data alone (mfal.evaluation_check), with the grid
    # basis only (with the graph Laplacian the path errs as much as LSTDf)
    if method == "mf":
        np.testing.assert_allclose(entry["lstd_minus_path"]["mean"], ev, atol=0.05)
        assert "predicted path, from the data alone" in text
    else:
        assert "lstd_minus_path" not in entry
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
    ("lqr", {"design": "grid"}, "design: must be one of"),
    # settings merge dict by dict, so only a plan that does not plan, or an unknown key,
    # is left to refuse
    ("wrist", {"model_free_plan": {"evaluation": "lstd"}},
     "model_free_plan: expected a dict with evaluation 'plan'"),
    ("lqr", {"plan": {"samples": 300, "points": 6, "ridg": 1.0}}, "plan: unknown ridg"),
    ("lqr", {"horizn": 3}, r"settings: unknown key\(s\) \['horizn'\]"),
    ("lqr", {"dt": float("nan")}, "dt: must be finite, got nan"),
    # a string for a number, or for a list, failed inside every trial with numpy's message
    ("wrist", {"target_deg": "18"}, r"target_deg: expected a number \(the default is"),
    ("wrist", {"starts_deg": "0"}, r"starts_deg: expected a list \(the default is"),
    ("wrist", {"auxiliary": [600]}, r"auxiliary: expected a dict \(the default is"),
    ("lqr", {"plan": None}, "plan: expected a dict")])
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


def test_oracle_check_is_the_oracles_own_error_at_the_true_weights():
    """Against an independent call of the same oracle at w*: its signed error is
    (v(w*) - expert) / range, and the check leaves MWAL's last record in place."""
    import json

    rng = np.random.default_rng(4)
    demos, ve = demonstrations(json.dumps(SETTINGS, sort_keys=True))
    plant, aux = wrist(), SETTINGS["auxiliary"]
    data = auxiliary_transitions(plant, SETTINGS["dt"], aux["samples"], rng,
                                 state_box=aux["state_box"], design=aux["design"])
    oracle = model_free_oracle(data, basis_from(SETTINGS), demos.start_states,
                               SETTINGS["horizon"], SETTINGS["model_free"], rng,
                               control_box=plant.control_bounds)
    oracle([0.2, 0.3, 0.5])
    before = oracle.last
    out = oracle_check(SETTINGS, oracle, plant)
    assert oracle.last is before
    expected = (oracle(SETTINGS["true_weights"]) - ve) / basis_from(SETTINGS).scales
    np.testing.assert_allclose(out["value_error_features"], expected, rtol=1e-9, atol=1e-12)
    assert out["value_error_true_weights"] == pytest.approx(np.mean(np.abs(expected)))
    # from the data alone, within 0.05 of the rollout's figure (measured 0.003-0.016)
    np.testing.assert_allclose(out["lstd_minus_path"], out["evaluation_error"], atol=0.05)
    # a cross-fitted oracle has no single fit to predict the path with: no estimate, no error
    crossed = model_free_oracle(data, basis_from(SETTINGS), demos.start_states,
                                SETTINGS["horizon"], {**SETTINGS["model_free"], "cross_fit": True},
                                rng, control_box=plant.control_bounds)
    assert "lstd_minus_path" not in oracle_check(SETTINGS, crossed, plant)


def test_the_value_line_counts_trials_run_before_the_check():
    """A study resumed from trial files written before the check records it for some
    trials only; the table says over how many its mean is."""
    from studies.wrist import _oracle_lines

    def metric(values):
        present = [v for v in values if v is not None]
        return {"mean": np.mean(present, axis=0).tolist(), "std": 0.0, "values": values}

    vec = [0.1, 0.0, 0.2]
    entry = {"value_error_true_weights": metric([0.1, None, 0.3]),
             **{k: metric([vec, None, vec]) for k in ("value_error_features",
                                                        "evaluation_error", "policy_gap")}}
    (line,) = [t for t in _oracle_lines({"mf": entry, "exact": {}}, ["exact", "mf"])
               if t.startswith("- ")]
    assert line.startswith("- mf: 0.200 ± 0.000 (over 2 of 3 trials: 1 ran before the check); "
                           "signed means v(w*) − expert (+0.100, +0.000, +0.200)")
    assert "predicted path" not in line  # trials from before the model-free estimate
    entry["lstd_minus_path"] = metric([vec, None, None])
    (line,) = [t for t in _oracle_lines({"mf": entry}, ["mf"]) if t.startswith("- ")]
    assert line.endswith("; LSTDf − predicted path, from the data alone (over 1 of 3 "
                         "trials) (+0.100, +0.000, +0.200)")
    entry["oracle_check_failed"] = metric([0.0, None, 1.0])
    entry["value_error_true_weights"] = metric([0.1, None, None])
    (line,) = [t for t in _oracle_lines({"mf": entry}, ["mf"]) if t.startswith("- ")]
    assert line.startswith("- mf: 0.100 ± 0.000 (over 1 of 3 trials: 1 of 3 trials' rollouts "
                           "diverged; 1 ran before the check)")


def test_a_failed_oracle_check_keeps_the_trials_learnt_weights(tmp_path, monkeypatch):
    """The check is a diagnostic: if its rollout fails, the trial still records what MWAL
    learnt, flags the check, and warns."""
    import studies.wrist as wrist_study

    def broken(*args, **kwargs):
        raise RolloutDiverged("plant: the rollout of the greedy policy left the finite states")

    monkeypatch.setattr(wrist_study, "greedy_policy_check", broken)
    with pytest.warns(UserWarning, match=r"the oracle check at w\* failed \(plant: the rollout"):
        summary = run_study("wrist", methods=["mf"], trials=1, seed=1, out=tmp_path, jobs=1,
                            progress=False, settings={"mwal": {"max_iterations": 3}})
    entry = summary["methods"]["mf"]
    assert entry["oracle_check_failed"]["mean"] == 1.0
    assert np.isfinite(entry["weight_error"]["mean"]) and "value_error_true_weights" not in entry
    assert "- mf: no value: 1 of 1 trials' rollouts on the true wrist diverged" in (
        tmp_path / "table.md").read_text()


def test_a_bad_input_to_the_oracle_check_still_fails_the_trial(monkeypatch):
    """Only a diverging rollout is the check's finding; any other error is a fault."""
    import studies.wrist as wrist_study

    def broken(*args, **kwargs):
        raise ValueError("expert_values: expected 3 finite values")

    monkeypatch.setattr(wrist_study, "greedy_policy_check", broken)
    with pytest.raises(ValueError, match="^expert_values: expected 3 finite values"):
        wrist_study.mf({**SETTINGS, "mwal": {**SETTINGS["mwal"], "max_iterations": 2}},
                       np.random.default_rng(0))
