"""The sensor-placement study end to end: simulated files -> loader -> preprocessing ->
cross-validated subsample -> model-free MWAL -> MACCEPA plans, through the runner."""

import json

import numpy as np

from studies.runner import run_study


def test_sensor_study_runs_from_files_and_records_table_two(tmp_path):
    summary = run_study("sensors", methods=["u1+u2"], trials=1, seed=3, out=tmp_path,
                        jobs=1, progress=False,
                        settings={"mwal": {"max_iterations": 3, "tol": 1e-6},
                                  "cross_validation": {"threshold": 1.0, "max_retries": 1}})
    entry = summary["methods"]["u1+u2"]
    w = np.array(entry["weights"]["mean"])
    assert w.shape == (3,) and np.all(w > 0) and abs(w.sum() - 1) < 1e-9
    # the first subsample passes the threshold 1.0 (held-out TD error 0.0101, measured)
    assert entry["cv_retries"]["mean"] == 0 and entry["cv_accepted"]["mean"] == 1.0
    assert 0 < entry["td_error"]["mean"] < 0.04  # measured 0.0119 (relative TD error)
    # the learnt weights' MACCEPA plans hit (1.7 deg measured; 34.9 deg under (0, 0.5, 0.5))
    assert entry["hit_error_maccepa"]["mean"] < 5.0
    assert "(u1, u2)" in (tmp_path / "table.md").read_text()
    # Fig. 4(d): the plans behind the hit error, one per start, ending where it says
    plans = np.array(json.loads(next(tmp_path.glob("trials/u1+u2/*.json")).read_text())
                     ["curves"]["plans"]["maccepa"])
    assert plans.shape == (5, 13)  # 5 starts, N + 1 = 0.24 s / 0.02 s + 1
    target = summary["settings"]["target_deg"]
    assert np.isclose(np.mean(np.abs(plans[:, -1] - target)), entry["hit_error_maccepa"]["mean"])
    assert (tmp_path / "transfer_maccepa.png").stat().st_size > 10_000


def test_every_channel_set_of_a_trial_learns_from_one_validated_subsample(tmp_path):
    # threshold -1: every attempt fails, so the best of three is kept; validated per channel
    # set, u1 and u1+u2 would keep different attempts
    summary = run_study("sensors", methods=["u1", "u1+u2"], trials=1, seed=3, out=tmp_path,
                        jobs=1, progress=False,
                        settings={"mwal": {"max_iterations": 2, "tol": 1e-6},
                                  "cross_validation": {"threshold": -1.0, "max_retries": 2}})
    a, b = (summary["methods"][m] for m in ("u1", "u1+u2"))
    assert a["cv_retries"]["mean"] == b["cv_retries"]["mean"] == 2
    assert a["cv_accepted"]["mean"] == b["cv_accepted"]["mean"] == 0.0
    assert a["cv_td_error"]["mean"] == b["cv_td_error"]["mean"] > 0
    assert a["td_error"]["mean"] != b["td_error"]["mean"]   # each set's own fit


def test_bad_sensor_settings_are_refused_before_anything_is_written(tmp_path):
    import pytest

    cases = (({"babbling": {"anticorr": 0.9}}, r"babbling: unknown option\(s\)"),
             ({"babbling": None}, "babbling: expected a dict"),
             ({"babbling": {"anticorrelation": 1.0}}, r"babbling_anticorrelation: must be in \[0"),
             ({"babbling": {"anticorrelation": "0.9"}},
              r"babbling.anticorrelation: expected a number \(the default is 0.95\), got '0.9'"),
             ({"babbling": {"gain": -2.0}}, r"babbling_gain: must be in \(0, inf\)"),
             ({"babbling": {"cutoff": 300.0}}, r"babbling_cutoff: must be in \(0, 250\)"),
             ({"subsample_space": "channels"}, "subsample_space: must be one of"),
             ({"subsample_method": "random"}, "subsample_method: must be 'grid' or 'kdtree'"),
             ({"sensor": [0.5]}, "sensor: expected a dict"),
             ({"sensor": {"gain": [1, 1, 1]}}, r"sensor: unknown field\(s\) \['gain'\]"),
             ({"sensor": {"mixing": [[1, 0], [0, 1]]}}, r"sensor.mixing: expected shape \(3, 2\)"),
             ({"sensor": {"noise_std": [0.1, -0.1, 0]}}, "sensor.noise_std: must be non-negative"),
             ({"sensor": {"mixing": [[1, 0], [0, 1], [float("nan"), 0]]}},
              r"sensor.mixing\[2\]\[0\]: must be finite, got nan"))
    for bad, message in cases:
        with pytest.raises(ValueError, match=message):
            run_study("sensors", methods=["u1"], trials=1, out=tmp_path / "s", jobs=1,
                      progress=False, settings=bad)
        assert not (tmp_path / "s").exists()


def test_the_sensor_setting_reaches_the_simulated_recordings():
    from studies import sensors

    # one start position (3 demonstrations, not 15) and short babbling: the gains are the point
    base = {**sensors.SETTINGS, "starts_deg": [0.0],
            "babbling": {**sensors.SETTINGS["babbling"], "samples": 2000, "bursts": 2}}
    _, default = sensors._recordings(4, sensors._key(base))
    _, doubled = sensors._recordings(4, sensors._key(
        {**base, "sensor": {"gains": [2.0, 1.6, 2.6], "noise_std": [0.0, 0.0, 0.0]}}))
    offsets = np.array([0.02, 0.01, 0.03])  # SensorModel's defaults, kept
    for a, b in zip(default, doubled):
        # same activations (same seed), gains doubled; the default's noise is 0.02
        np.testing.assert_allclose(b.emg - offsets, 2 * (a.emg - offsets), atol=0.2)
        assert np.std(b.emg - offsets - 2 * (a.emg - offsets)) < 0.06


def test_the_table_reports_table_two_deviations_from_all_three_channels():
    from studies import sensors

    def entry(w):
        return {"weights": {"mean": w, "std": [0.0] * 3}, "cv_retries": {"mean": 0.0},
                "hit_error_maccepa": {"mean": 1.0}, "impact_velocity_maccepa": {"mean": 9.0},
                "effort_maccepa": {"mean": 0.1}}
    means = {"u1": [0.7, 0.0, 0.3], "u2": [0.5, 0.0, 0.5], "u3": [0.45, 0.05, 0.5],
             "u1+u2": [0.52, 0.02, 0.46], "u1+u3": [0.5, 0.03, 0.47],
             "u2+u3": [0.5, 0.06, 0.44], "u1+u2+u3": [0.5, 0.03, 0.47]}
    methods = {m: entry(w) for m, w in means.items()}
    dev = sensors.table_two_deviations(methods)
    assert dev["u1+u2+u3"] == 0.0
    np.testing.assert_allclose([dev["u1"], dev["u1+u2"], dev["u2+u3"], dev["u3"]],
                               [0.2, 0.02, 0.03, 0.05])
    text = sensors.table({"methods": methods, "trials": 1, "seed": 0,
                          "true_weights": [0.5, 0.03, 0.47]})
    assert "pairs (u1, u2) 0.020, (u1, u3) 0.000, (u2, u3) 0.030" in text
    assert "single channels u1 0.200, u2 0.030, u3 0.050" in text
    del methods["u3"]  # an incomplete study has no Table II line
    assert sensors.table_two_deviations(methods) is None
    assert "standard error" not in text  # no per-trial values: no standard errors
    assert "Deviation from all three" not in sensors.table({"methods": methods, "trials": 1,
                                                             "seed": 0, "true_weights": [1, 0, 0]})


def test_table_two_standard_errors_pair_the_trials():
    from studies import sensors
    rng = np.random.default_rng(0)
    base = rng.dirichlet([5, 1, 5], size=4)  # the trials' all-three weights, widely spread
    shift = {"u1": [0.2, 0.0, -0.2], "u2": [0.0, 0.0, 0.0], "u3": [-0.05, 0.0, 0.05],
             "u1+u2": [0.01, 0.0, -0.01], "u1+u3": [0.0, 0.0, 0.0],
             "u2+u3": [0.0, 0.03, -0.03], "u1+u2+u3": [0.0, 0.0, 0.0]}
    noise = np.array([[0.01, 0, -0.01], [-0.01, 0, 0.01], [0.02, 0, -0.02], [-0.02, 0, 0.02]])

    def entry(values):
        values = [None if v is None else list(v) for v in values]
        ok = np.array([v for v in values if v is not None])
        return {"weights": {"mean": ok.mean(0).tolist(), "std": ok.std(0).tolist(),
                            "values": values}}
    methods = {m: entry(base + s + (noise if m == "u1" else 0)) for m, s in shift.items()}
    se = sensors.table_two_standard_errors(methods)
    # the trials' own spread cancels in the paired differences
    assert se["u2"] == 0.0 and se["u1+u3"] == 0.0 and se["u1+u2+u3"] == 0.0
    np.testing.assert_allclose(se["u3"], 0.0, atol=1e-15)
    np.testing.assert_allclose(se["u1"], np.std(noise[:, 0], ddof=1) / 2)
    # a trial a set did not finish is left out of the pairs; one pair left is no error
    methods["u2"]["weights"]["values"][1] = None
    assert sensors.table_two_standard_errors(methods)["u2"] == 0.0
    methods["u2"]["weights"]["values"][2:] = [None, None]
    assert np.isnan(sensors.table_two_standard_errors(methods)["u2"])
    methods["u2"]["weights"]["values"] = methods["u2"]["weights"]["values"][:3]
    assert sensors.table_two_standard_errors(methods) is None  # trials no longer line up
    del methods["u2"]["weights"]["values"]  # a summary without per-trial values
    assert sensors.table_two_standard_errors(methods) is None


def test_the_table_shows_the_standard_errors_of_the_deviations():
    from studies import sensors

    def entry(values):
        return {"weights": {"mean": np.mean(values, 0).tolist(), "std": [0.0] * 3,
                            "values": values},
                "cv_retries": {"mean": 0.0}, "hit_error_maccepa": {"mean": 1.0},
                "impact_velocity_maccepa": {"mean": 9.0}, "effort_maccepa": {"mean": 0.1}}
    all3 = [[0.5, 0.03, 0.47], [0.6, 0.03, 0.37]]
    methods = {m: entry(all3) for m in sensors.COMBINATIONS}
    # d(w1) = 0.2, 0.1: mean 0.15, standard error 0.0707 / sqrt(2)
    methods["u1"] = entry([[0.7, 0.03, 0.27], [0.7, 0.03, 0.27]])
    text = sensors.table({"methods": methods, "trials": 2, "seed": 0,
                          "true_weights": [0.5, 0.03, 0.47]})
    assert "u1 0.150 ± 0.050" in text
    assert "(u1, u2) 0.000 ± 0.000" in text
    # runs that ended on the simplex's edge; "-" for a summary from before the metric
    # both run counts "-": edge and iteration cap unrecorded
    assert "| (u3) | 0.55 ± 0.00 |" in text and text.count("| - | - |") == 7
    methods["u3"]["on_boundary"] = {"mean": 0.5, "values": [1.0, 0.0]}
    methods["u2"]["on_boundary"] = {"mean": 1.0, "values": [1.0, None]}
    text = sensors.table({"methods": methods, "trials": 2, "seed": 0,
                          "true_weights": [0.5, 0.03, 0.47]})
    assert f"{sensors.PAPER['u3']} | 1 / 2 |" in text
    assert f"{sensors.PAPER['u2']} | 1 / 1 |" in text  # a run without the metric is not counted
    assert text.count("| - | - |") == 5
    methods["u1"]["converged"] = {"mean": 0.5, "values": [1.0, 0.0]}
    text = sensors.table({"methods": methods, "trials": 2, "seed": 0,
                          "true_weights": [0.5, 0.03, 0.47]})
    assert f"{sensors.PAPER['u1']} | - | 1 / 2 |" in text  # one of two runs at the cap


def test_one_trial_gives_deviations_without_standard_errors():
    from studies import sensors
    entry = {"weights": {"mean": [0.5, 0.03, 0.47], "std": [0.0] * 3,
                         "values": [[0.5, 0.03, 0.47]]},
             "cv_retries": {"mean": 0.0}, "hit_error_maccepa": {"mean": 1.0},
             "impact_velocity_maccepa": {"mean": 9.0}, "effort_maccepa": {"mean": 0.1}}
    text = sensors.table({"methods": {m: entry for m in sensors.COMBINATIONS}, "trials": 1,
                          "seed": 0, "true_weights": [0.5, 0.03, 0.47]})
    assert "(u1, u2) 0.000," in text and "0.000 ±" not in text and "standard error" not in text


def test_the_tables_name_the_learners_basis_and_a_single_trial_shows_no_spread():
    # a reproduction review: "mf 0.081 [0.033]" set the paper's Laplacian beside another basis,
    # and one trial printed "0.87 ± 0.00" beside the paper's s.d.
    from studies import sensors, wrist, wrist_table
    entry = {"weights": {"mean": [0.87, 0.02, 0.11], "std": [0.0] * 3,
                         "values": [[0.87, 0.02, 0.11]]},
             "cv_retries": {"mean": 0.0}, "hit_error_maccepa": {"mean": 1.0},
             "impact_velocity_maccepa": {"mean": 9.0}, "effort_maccepa": {"mean": 0.1}}
    summary = {"methods": {m: entry for m in sensors.COMBINATIONS}, "trials": 1, "seed": 0,
               "true_weights": [0.5, 0.03, 0.47], "settings": sensors.SETTINGS}
    text = sensors.table(summary)
    assert "| (u1) | 0.87 | 0.02 | 0.11 |" in text and "0.87 ±" not in text
    assert "the study's `quadratic_grid`" in text and "not the paper's graph Laplacian" in text
    two = {**entry, "weights": {**entry["weights"], "values": [[0.87, 0.02, 0.11]] * 2}}
    assert "| (u1) | 0.87 ± 0.00 |" in sensors.table({**summary, "methods": {
        m: two for m in sensors.COMBINATIONS}})
    assert "mf uses the study's `quadratic_grid` value basis" in wrist_table._mf_basis_note(
        {"settings": wrist.SETTINGS})
    assert wrist_table._mf_basis_note({"settings": {"model_free": {"basis": "laplacian"}}}) == \
        "mf uses the paper's graph-Laplacian value basis."


def test_a_channel_named_twice_is_said_so_and_one_trial_is_one_trial():
    import pytest
    from studies import sensors

    with pytest.raises(ValueError, match=r"^methods: 'u2\+u1\+u2' names u2 more than once"):
        sensors.method_name("u2+u1+u2")
    assert sensors.method_name(" u2 + u1 ") == "u1+u2" and sensors.method_name("u4") == "u4"
    text = sensors.table({"methods": {}, "trials": 1, "seed": 0, "true_weights": [1, 0, 0]})
    assert text.startswith("# Sensor-placement study (Table II), 1 trial, ")
