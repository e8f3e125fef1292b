"""Resuming checks that each saved trial belongs where it lies (review, 2026-12-17).

A folder whose ``study.json`` was deleted used to resume another seed's trials under
the new seed, a copied trial file counted twice, and some damaged records failed
with numpy's or Python's own errors instead of naming the file.
"""

import json

import numpy as np
import pytest

from studies.records import read_trial
from studies.runner import Study, load_trials, run_study, trial_seed


def _draw(settings, rng):
    return {"metrics": {"x": float(rng.uniform()), "weights": [0.5, 0.5]},
            "curves": {"J_MWAL": [1.0, 0.5], "plans": {"q": [0.1, 0.2]}}}


STUDY = Study("records", {}, {"a": _draw, "b": _draw}, ("a", "b"))


def run(out, **kw):
    return run_study(STUDY, trials=2, out=out, jobs=1, progress=False, **kw)


def test_trials_of_another_seed_are_refused_after_study_json_is_lost(tmp_path):
    first = run(tmp_path, seed=0)
    (tmp_path / "study.json").unlink()
    with pytest.raises(ValueError, match=r"a/0000.json: not a valid trial record \(it was run "
                                         r"with trial seed .* not this study's .*another "
                                         r"--seed.*delete it"):
        run(tmp_path, seed=5)
    fresh = run(tmp_path / "fresh", seed=5)
    assert fresh["methods"]["a"]["x"]["values"] != first["methods"]["a"]["x"]["values"]


def test_a_copied_or_moved_trial_file_is_no_new_trial(tmp_path):
    run(tmp_path)
    trials = tmp_path / "trials"
    (trials / "a" / "0001.json").write_text((trials / "a" / "0000.json").read_text())
    with pytest.raises(ValueError, match=r"a/0001.json: .*records trial 0, not 1 \(a copied"):
        run(tmp_path)
    with pytest.raises(ValueError, match=r"a/0001.json: .*records trial 0, not 1"):
        load_trials(tmp_path)
    (trials / "a" / "0001.json").write_text((trials / "b" / "0001.json").read_text())
    with pytest.raises(ValueError, match=r"a/0001.json: .*records method 'b', not 'a'"):
        run(tmp_path)


@pytest.mark.parametrize("change, problem", [
    ({"metrics": {}}, None),                                  # empty metrics: still a record
    ({"metrics": None}, r"metrics: not a JSON object"),
    ({"metrics": {"x": "abc"}}, r"metrics: x is 'abc', not numbers"),
    ({"metrics": {"weights": [0.5, "0.5"]}}, r"metrics: weights is \[0.5, '0.5'\]"),
    ({"metrics": {"x": {"a": 1.0}}}, r"metrics: x is \{'a': 1.0\}, not numbers"),
    ({"curves": [1.0]}, r"curves: not a JSON object"),
    ({"curves": {"plans": {"q": ["x"]}}}, r"curves: plans is"),
    ({"trial": True}, r"it records trial True, not 1"),
])
def test_a_damaged_trial_record_is_named_with_the_remedy(tmp_path, change, problem):
    run(tmp_path)
    path = tmp_path / "trials" / "a" / "0001.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), **change}))
    if problem is None:  # a record without metrics is odd but whole: resumed, not re-run
        summary = run(tmp_path)
        assert json.loads((tmp_path / "summary.json").read_text()) == summary
        values = summary["methods"]["a"]["x"]["values"]
        assert len(values) == 2 and values[0] is not None and values[1] is None
        assert json.loads(path.read_text())["metrics"] == {}
        return
    with pytest.raises(ValueError, match=rf"0001.json: not a valid trial record \({problem}"
                                         rf".*delete it to run that trial again"):
        run(tmp_path)


@pytest.mark.parametrize("content, problem", [
    ("[1, 2]", r"a JSON list, not an object"),
    ("{", r"unreadable JSON: Expecting property name"),
    ('{"method": "a", "trial": 1, "seed": 3, "metrics": {}}', r"missing curves"),
])
def test_an_unreadable_or_incomplete_record_says_what_is_wrong(tmp_path, content, problem):
    run(tmp_path)
    (tmp_path / "trials" / "a" / "0001.json").write_text(content)
    with pytest.raises(ValueError, match=rf"0001.json: not a valid record \({problem}"):
        run(tmp_path)


def test_a_seed_independent_method_resumes_under_any_seed(tmp_path):
    study = Study("records", {}, {"a": _draw}, ("a",), seed_independent=("a",))
    first = run_study(study, trials=2, out=tmp_path, jobs=1, progress=False, seed=0)
    path = tmp_path / "trials" / "a" / "0000.json"
    saved = path.read_text()
    assert read_trial(path, "a", 0, None)["seed"] == trial_seed(0, 0)
    assert [p.name for p in path.parent.iterdir()] == ["0000.json"]  # one trial, not two
    for seed in (5, 11):  # a lost study.json, then any other seed: the record is reused
        (tmp_path / "study.json").unlink()
        again = run_study(study, trials=2, out=tmp_path, jobs=1, progress=False, seed=seed)
        assert path.read_text() == saved
        assert again["methods"]["a"] == first["methods"]["a"]
    assert first["methods"]["a"]["seed_independent"] is True


def test_a_study_with_other_settings_says_what_differs(tmp_path):
    run(tmp_path, settings={"true_weights": [0.5, 0.5], "eps": 0.1})
    with pytest.raises(ValueError, match=r"other settings or seed \(seed: 0 there, 3 here; "
                                         r"settings.eps: 0.1 there, 0.2 here\)"):
        run(tmp_path, seed=3, settings={"true_weights": [0.5, 0.5], "eps": 0.2})
    with pytest.raises(ValueError, match=r"settings.true_weights: \[0.5, 0.5\] there, "
                                         r"\[0.25, 0.75\] here"):
        run(tmp_path, settings={"true_weights": [1, 3], "eps": 0.1})


def test_a_metric_missing_from_one_trial_counts_as_nan_and_mismatched_shapes_are_named(tmp_path):
    run(tmp_path)
    path = tmp_path / "trials" / "a" / "0001.json"
    rec = json.loads(path.read_text())
    path.write_text(json.dumps({**rec, "metrics": {"x": rec["metrics"]["x"]}}))
    summary = run(tmp_path)
    weights = summary["methods"]["a"]["weights"]
    assert weights["mean"] == [0.5, 0.5] and weights["values"][1] is None
    path.write_text(json.dumps({**rec, "metrics": {**rec["metrics"], "weights": [0.5, 0.4, 0.1]}}))
    with pytest.raises(ValueError, match=r"a: metric weights: the trials record values of "
                                         r"different shapes \(\[\(2,\), \(3,\)\]\); delete"):
        run(tmp_path)


def test_a_seed_independent_method_reuses_its_record_under_another_seed(tmp_path):
    study = Study("records", {}, {"a": _draw, "b": _draw}, ("a", "b"), seed_independent=("a",))
    first = run_study(study, trials=2, out=tmp_path, jobs=1, progress=False, seed=0)
    (tmp_path / "study.json").unlink()
    (tmp_path / "trials" / "b").rename(tmp_path / "b-seed0")  # b depends on the seed
    again = run_study(study, trials=2, out=tmp_path, jobs=1, progress=False, seed=5)
    assert again["methods"]["a"]["x"]["values"] == first["methods"]["a"]["x"]["values"]
    assert again["methods"]["b"]["x"]["values"] != first["methods"]["b"]["x"]["values"]


def test_a_trial_whose_metrics_are_null_resumes_and_counts_as_nan(tmp_path):
    # an oracle failure records NaN, which JSON writes as null
    run(tmp_path)
    path = tmp_path / "trials" / "a" / "0001.json"
    rec = json.loads(path.read_text())
    path.write_text(json.dumps({**rec, "metrics": {"x": None, "weights": [None, None]}}))
    summary = run(tmp_path)
    assert summary["methods"]["a"]["x"]["values"][1] is None
    assert summary["methods"]["a"]["weights"]["mean"] == [0.5, 0.5]


def test_a_nan_metric_is_counted_and_the_tables_say_k_of_n():
    """A reviewer's case: costs (-0.5, NaN, -0.7) averaged to -0.6 with nothing saying one
    trial failed.  The aggregate now counts the finite trials and both tables show it."""
    from studies import lqr, wrist_table
    from studies.records import coverage
    from studies.summary import _aggregate, _jsonable

    values = _jsonable([-0.5, float("nan"), -0.7])
    entry = {"cost_human": _aggregate(values), "weights": _aggregate(
        _jsonable([[0.5, 0.5], [np.nan, 0.5], [0.3, 0.7]]))}
    assert entry["cost_human"]["mean"] == pytest.approx(-0.6)
    assert entry["cost_human"]["count"] == 2 and entry["weights"]["count"] == 2
    assert coverage(entry, "cost_human") == " (2 of 3 trials)"
    assert wrist_table._fmt(entry, "cost_human") == "-0.600 ± 0.100 (2 of 3 trials)"
    assert lqr._cell(entry, "cost_human") == "-600 ± 1e+02 (2 of 3 trials)"
    complete = {"x": _aggregate([1.0, 2.0])}
    assert complete["x"]["count"] == 2 and coverage(complete, "x") == ""
    # summaries written before the count existed: the nulls still show
    assert coverage({"x": {"mean": 1.0, "std": 0.0, "values": [1.0, None]}}, "x") \
        == " (1 of 2 trials)"
