"""Simulated recordings: sensors, files round trip, and the pipeline against the true plans."""

import numpy as np
import pytest

from mfal.babbling import transitions_from_recordings
from mfal.preprocessing import preprocess_trial
from mfal.recordings import load_recordings
from models import wrist
from ocp import solve_dms
from studies.recordings_sim import (
    ExperimentSettings,
    SensorModel,
    hitting_problem,
    holding_activation,
    simulate_babbling,
    simulate_demonstration_trials,
    write_simulated_recordings,
)

SMALL = ExperimentSettings(starts_deg=(-20.0, 10.0), trials_per_start=2,
                           babbling_samples=3000, babbling_bursts=2)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    directory = tmp_path_factory.mktemp("sim")
    paths = write_simulated_recordings(directory, seed=3, settings=SMALL)
    return directory, paths


def test_sensor_model_gains_crosstalk_and_noise():
    sensor = SensorModel()
    a = np.random.default_rng(0).uniform(0, 1, (20000, 2))
    u = sensor.measure(a, np.random.default_rng(1))
    # Least squares recovers gain * mixing and the offsets; residual std is the noise.
    design = np.hstack([a, np.ones((len(a), 1))])
    coef, *_ = np.linalg.lstsq(design, u, rcond=None)
    expected = (np.asarray(sensor.mixing) * np.asarray(sensor.gains)[:, None]).T
    np.testing.assert_allclose(coef[:2], expected, atol=2e-3)
    np.testing.assert_allclose(coef[2], sensor.offsets, atol=2e-3)
    np.testing.assert_allclose((u - design @ coef).std(axis=0), sensor.noise_std, rtol=0.03)
    with pytest.raises(ValueError, match="mixing"):
        SensorModel(mixing=((1.0, 0.0),))


@pytest.mark.parametrize("angle, muscle", [(np.deg2rad(10.0), 0), (np.deg2rad(-30.0), 1)])
def test_holding_activation_keeps_the_wrist_still(angle, muscle):
    plant = wrist()
    u = holding_activation(plant, angle)
    assert u[1 - muscle] == 0.0 and 0.0 < u[muscle] < 1.0
    assert float(plant.dynamics([angle, 0.0], u)[1]) == pytest.approx(0.0, abs=1e-9)


def test_files_round_trip_and_reproduce_the_seed(written):
    directory, paths = written
    assert [p.name for p in paths[:2]] == ["demo_-020deg_0.csv", "demo_-020deg_1.csv"]
    recs = load_recordings(directory, expected_rate=500.0)
    rng = np.random.default_rng(3)
    again = (simulate_demonstration_trials(SMALL, SensorModel(), rng)
             + simulate_babbling(SMALL, SensorModel(), rng))
    by_source = {r.source.split("/")[-1]: r for r in recs}
    for path, mem in zip(paths, again):
        rec = by_source[path.name]
        assert (rec.kind, rec.start_label, rec.channels) == (mem.kind, mem.start_label,
                                                             ("u1", "u2", "u3"))
        np.testing.assert_allclose(rec.angle, mem.angle, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(rec.emg, mem.emg, rtol=1e-9, atol=1e-12)
    assert sum(r.n_samples for r in recs if r.kind == "babbling") == 3000


def test_npz_files_hold_the_same_numbers(tmp_path, written):
    settings = ExperimentSettings(starts_deg=(-20.0,), trials_per_start=1,
                                  babbling_samples=500, babbling_bursts=1)
    csv_recs = load_recordings(write_simulated_recordings(tmp_path / "c", 9, settings))
    npz_recs = load_recordings(write_simulated_recordings(tmp_path / "n", 9, settings, fmt="npz"))
    for a, b in zip(csv_recs, npz_recs):
        np.testing.assert_allclose(a.emg, b.emg, rtol=1e-9, atol=1e-12)
        assert a.metadata == b.metadata


def test_pipeline_recovers_the_executed_plans(written):
    directory, _ = written
    recs = load_recordings(directory, kind="demonstration")
    plant = wrist()
    for rec in recs:
        x, u, t_impact = preprocess_trial(rec, ["u1", "u2"], SMALL.dt, SMALL.duration)
        assert t_impact == pytest.approx(float(rec.metadata["true_impact_time"]), abs=1e-3)
        plan = solve_dms(hitting_problem(SMALL, plant,
                                         np.deg2rad(float(rec.metadata["start_deg"]))))
        # Angle noise 0.1 deg, sensor noise 0.02: errors are filter and noise sized.
        assert np.abs(np.rad2deg(x[:, 0] - plan.x[:, 0])).max() < 0.4
        assert abs(x[-1, 1] - plan.x[-1, 1]) < 1.5           # impact velocity [rad/s]
        assert np.sqrt(np.mean((x[:, 1] - plan.x[:, 1]) ** 2)) < 1.0
        clean = plan.u @ np.asarray(SensorModel().mixing)[:2].T * [1.0, 0.8] + [0.02, 0.01]
        assert np.sqrt(np.mean((u - clean) ** 2)) < 0.05


def test_babbling_transitions_cover_the_demonstrations(written):
    directory, _ = written
    recs = load_recordings(directory, kind="babbling")
    tr = transitions_from_recordings(recs, ["u1", "u2", "u3"], SMALL.dt)
    assert tr.M == 3000 - 2 * 10
    q = np.rad2deg(tr.x[:, 0])
    assert q.min() < -20.0 and q.max() > 18.4
    assert np.abs(tr.x[:, 1]).max() > 10.0


def test_reciprocal_babbling_moves_faster_than_independent_drives():
    sensor = SensorModel(noise_std=(0.0, 0.0, 0.0))
    G = np.asarray(sensor.mixing)[:2] * np.asarray(sensor.gains)[:2, None]
    stats = {}
    for share in (0.0, 0.95):
        s = ExperimentSettings(babbling_samples=6000, babbling_bursts=1,
                               babbling_anticorrelation=share)
        rec = simulate_babbling(s, sensor, np.random.default_rng(0))[0]
        a = np.linalg.solve(G, (rec.emg[:, :2] - sensor.offsets[:2]).T).T
        qd = np.gradient(rec.angle, 1 / s.sample_rate)
        stats[share] = (np.corrcoef(a.T)[0, 1], np.mean(np.abs(qd) > 15.0))
    assert abs(stats[0.0][0]) < 0.2              # independent drives
    assert stats[0.95][0] < -0.8                 # flexor up, extensor down
    assert stats[0.95][1] > 1.5 * stats[0.0][1]  # more time in fast movement
    with pytest.raises(ValueError, match=r"babbling_anticorrelation: must be in \[0, 1\)"):
        simulate_babbling(ExperimentSettings(babbling_anticorrelation=1.0), sensor,
                          np.random.default_rng(0))


@pytest.mark.parametrize("field, value, message", [
    ("babbling_samples", 1.5, "babbling_samples: must be a whole number"),
    ("babbling_bursts", "5", "babbling_bursts: must be a whole number"),
    ("babbling_bursts", 0, "babbling_bursts: need at least one burst"),
    ("babbling_cutoff", 250.0, r"babbling_cutoff: must be in \(0, 250\)"),
    ("babbling_gain", True, r"babbling_gain: must be in \(0, inf\)"),
    ("babbling_anticorrelation", float("nan"), r"babbling_anticorrelation: must be in \[0, 1\)"),
])
def test_bad_babbling_fields_are_refused_by_name(field, value, message):
    with pytest.raises(ValueError, match=message):
        simulate_babbling(ExperimentSettings(**{field: value}), SensorModel(),
                          np.random.default_rng(0))


def test_whole_number_babbling_counts_from_json_are_accepted():
    s = ExperimentSettings(babbling_samples=600.0, babbling_bursts=np.int64(2))
    recs = simulate_babbling(s, SensorModel(), np.random.default_rng(0))
    assert [len(r.time) for r in recs] == [300, 300]


def test_whitened_channel_sets_learn_one_value_from_files(tmp_path):
    """Table II end to end: noise-free sensors, files, loader, smoothing, transitions and a
    whitened oracle give (u1, u2), (u1, u3), (u2, u3) and all three one v(w); single
    channels, which see less, differ."""
    from mfal.babbling import subsample_uniform
    from ocp import hitting_basis
    from studies.mf_setup import model_free_oracle
    write_simulated_recordings(tmp_path, seed=5, settings=SMALL,
                               sensor=SensorModel(noise_std=(0.0, 0.0, 0.0)))
    babbling = load_recordings(tmp_path, kind="babbling")
    everything = transitions_from_recordings(babbling, ["u1", "u2", "u3"], SMALL.dt)
    rows = subsample_uniform(everything, 600, np.random.default_rng(0), space="state-change")
    starts = np.array([[np.deg2rad(-20.0), 0.0], [np.deg2rad(10.0), 0.0]])
    options = {"basis": "quadratic_grid", "points": [8, 4], "ridge": 2e-2,
               "action_candidates": 32, "action_candidates_space": "state-change",
               "whiten_controls": True}
    w = np.array([0.5, 0.03, 0.47])
    values = {}
    for channels in (["u1", "u2"], ["u1", "u3"], ["u2", "u3"], ["u1", "u2", "u3"], ["u1"]):
        data = transitions_from_recordings(babbling, channels, SMALL.dt).subset(rows)
        oracle = model_free_oracle(data, hitting_basis(), starts, 12, options,
                                   np.random.default_rng(1))
        values["+".join(channels)] = oracle(w)
    for name in ("u1+u3", "u2+u3", "u1+u2+u3"):
        np.testing.assert_allclose(values[name], values["u1+u2"], rtol=1e-7, atol=1e-9)
    assert np.abs(values["u1"] - values["u1+u2"]).max() > 1e-4
    raw = {**options, "whiten_controls": False}
    unwhitened = [model_free_oracle(transitions_from_recordings(babbling, c, SMALL.dt)
                                    .subset(rows), hitting_basis(), starts, 12, raw,
                                    np.random.default_rng(1))(w)
                  for c in (["u1", "u2"], ["u1", "u3"])]
    assert np.abs(unwhitened[0] - unwhitened[1]).max() > 1e-4  # the raw channels' fits differ
