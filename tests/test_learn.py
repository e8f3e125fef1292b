"""`mfal learn` and studies.learn: cost weights from a folder of recording files."""

import dataclasses
import json
import shutil

import numpy as np
import pytest

from mfal.recordings import load_recording, load_recordings, save_recording
from studies.cli import main
from studies.learn import SETTINGS, learn_from_recordings, maccepa_transfer
from studies.recordings_sim import write_simulated_recordings


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    folder = tmp_path_factory.mktemp("recordings")
    write_simulated_recordings(folder, seed=3)
    return folder


def test_mfal_learn_equals_the_python_call_and_plans_maccepa(recordings, tmp_path, capsys):
    """The command loads the folder, learns with the default settings and seed 0, and writes
    what learn_from_recordings returns; MACCEPA then plans from the demonstrations' starts."""
    out, plot = tmp_path / "learnt.json", tmp_path / "learnt.png"
    assert main(["learn", str(recordings), "--channels", "u1, u2", "--maccepa",
                 "--out", str(out), "--plot", str(plot)]) == 0
    assert plot.stat().st_size > 20_000
    printed = capsys.readouterr().out
    result = json.loads(out.read_text())
    learnt = learn_from_recordings(load_recordings(recordings, kind="demonstration"),
                                   load_recordings(recordings, kind="babbling"),
                                   ["u1", "u2"], None, np.random.default_rng(0))
    assert result["weights"] == learnt.weights.tolist()
    assert f"{learnt.weights[0]:.4f}" in printed and "from u1, u2:" in printed
    assert result["channels"] == ["u1", "u2"] and result["settings"] == SETTINGS
    np.testing.assert_allclose(sum(result["weights"]), 1.0, atol=1e-12)
    assert result["mwal"]["status"] == "converged"
    # the paper's 900 + 200 of the babbling's 5 x 3000 samples (one lost per trial to dt)
    assert result["subsample"]["train"] == 900 and result["subsample"]["test"] == 200
    assert result["transitions"] == 5 * (3000 - 10)
    assert result["demonstrations"]["labels"] == ["10", "0", "-10", "-20", "-30"]
    np.testing.assert_allclose(np.rad2deg(result["demonstrations"]["start_states"])[:, 0],
                               [10, 0, -10, -20, -30], atol=1.5)
    # MACCEPA plans from the demonstrations' start angles, scored under the learnt weights
    starts = np.rad2deg(learnt.demonstrations.start_states[:, 0])
    behaviour, angles = maccepa_transfer({}, learnt.weights, starts, learnt.weights)
    assert result["maccepa"] == behaviour and behaviour["plans_converged_maccepa"] == 1.0
    np.testing.assert_allclose(angles[:, 0], starts, atol=1e-9)
    np.testing.assert_allclose(np.mean(np.abs(angles[:, -1] - 18.4)),
                               behaviour["hit_error_maccepa"], rtol=1e-12)


def test_mfal_learn_same_seed_same_weights_other_seed_other_draw(recordings, tmp_path):
    runs = {}
    for name, seed in (("a", "1"), ("b", "1"), ("c", "2")):
        out = tmp_path / f"{name}.json"
        assert main(["learn", str(recordings), "--seed", seed, "--out", str(out)]) == 0
        runs[name] = json.loads(out.read_text())
    assert runs["a"] == runs["b"]
    # the seed draws the greedy step's recorded actions (the subsample here passes at once)
    assert runs["a"]["weights"] != runs["c"]["weights"]


def test_mfal_learn_settings_file_overrides_merge(recordings, tmp_path):
    """A settings file tunes one option and keeps the others; --dt wins over the defaults."""
    settings = tmp_path / "s.json"
    settings.write_text(json.dumps({"mwal": {"max_iterations": 3}}))
    out = tmp_path / "learnt.json"
    assert main(["learn", str(recordings), "--settings", str(settings), "--dt", "0.03",
                 "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["mwal"]["iterations"] == 3 and result["mwal"]["status"] == "max_iterations"
    assert result["settings"]["mwal"]["cycle_tol"] == SETTINGS["mwal"]["cycle_tol"]
    assert result["settings"]["dt"] == 0.03 and result["channels"] == ["u1", "u2", "u3"]


@pytest.mark.parametrize("args, message", [
    (["--channels", "u1,u9"], "channels: missing ['u9']"),
    (["--channels", "u1,,u2"], "--channels: an empty channel name"),
    (["--channels", "u2,u2"], "--channels: u2 named more than once"),
    (["--dt", "-0.02"], "--dt: must be positive and finite"),
    (["--duration", "nan"], "--duration: must be positive and finite"),
    (["--duration", "0.25"], "not a whole number of control periods"),
    (["--duration", "30"], "shorter than the required 30 s"),
    (["--rate", "1000"], "sample_rate: 500 Hz, expected 1000 Hz"),
    (["--dt", "0.001"], "dt: 0.001 s is shorter than the recordings' sample period 0.002 s"),
    (["--target-deg", "inf"], "--target-deg: must be finite"),
    (["--rate", "-5"], "--rate: must be positive and finite"),
    (["--seed", "-1"], "--seed: must be a non-negative integer"),
    (["--out", "/nonexistent/learnt.json"], "--out: folder '/nonexistent' does not exist"),
    (["--out", "/tmp"], "--out: '/tmp' is a folder"),
    (["--plot", "learnt.txt"], "plot: 'learnt.txt' needs a figure suffix"),
])
def test_mfal_learn_names_bad_arguments(recordings, capsys, args, message):
    assert main(["learn", str(recordings), *args]) == 2
    err = capsys.readouterr().err
    assert message in err, err


@pytest.mark.parametrize("text, message", [
    ('{"horizn": 3}', r"settings: unknown key(s) ['horizn']; known:"),
    ('{"model_free": {"ridge": "x"}}', "model_free.ridge: expected a number"),
    ("nope", "is not JSON"),
    ("[1]", "must hold a JSON object of overrides, got list"),
    ('{"mwal": {"max_iter": 5}}', "mwal: unknown option(s) ['max_iter']"),
    ('{"mwal": null}', "mwal: expected a dict, got None"),
    ('{"cross_validation": {"treshold": 0.5}}', "cross_validation: expected the keys"),
    ('{"cross_validation": {"threshold": true, "max_retries": 1}}',
     "threshold: must be a finite number"),
    ('{"n_train": 0}', "n_train: must be an integer >= 1"),
    ('{"n_train": 20000}', "n_train, n_test: 20000 + 200 exceed the babbling's 14950"),
    ('{"subsample_space": "x"}', "subsample_space: must be one of"),
    ('{"solver": "foo"}', "solver: unknown solver 'foo'"),
    ('{"model_free": {"basis": "laplacian"}}', "laplacian basis needs n_eigenvectors"),
    ('{"model_free": {"basis": "laplacian", "n_eigenvectors": 9, "kk": 3}}',
     "model_free: unknown option(s) ['kk'] for the laplacian basis"),
])
def test_mfal_learn_names_bad_settings_files(recordings, tmp_path, capsys, text, message):
    path = tmp_path / "s.json"
    path.write_text(text)
    assert main(["learn", str(recordings), "--settings", str(path)]) == 2
    assert message in capsys.readouterr().err


def test_mfal_learn_names_missing_folders_files_and_kinds(recordings, tmp_path, capsys):
    assert main(["learn", str(tmp_path / "none")]) == 2
    assert "is not a folder" in capsys.readouterr().err
    assert main(["learn", str(recordings), "--settings", str(tmp_path / "none.json")]) == 2
    assert "--settings: cannot read" in capsys.readouterr().err
    demos_only = tmp_path / "demos"
    demos_only.mkdir()
    for f in recordings.glob("demo_*"):
        shutil.copy(f, demos_only)
    assert main(["learn", str(demos_only)]) == 2
    assert "holds no babbling trial (metadata kind=babbling)" in capsys.readouterr().err


def test_mfal_learn_requires_the_demonstrations_channels_of_every_file(recordings, tmp_path,
                                                                       capsys):
    """Without --channels the control is every channel of the demonstrations: a babbling
    file that lacks one is named, rather than learning from fewer channels unnoticed."""
    for f in recordings.iterdir():
        shutil.copy(f, tmp_path)
    r = load_recording(tmp_path / "babbling_0.csv")
    save_recording(dataclasses.replace(r, emg=r.emg[:, :2], channels=r.channels[:2]),
                   tmp_path / "babbling_0.csv")
    assert main(["learn", str(tmp_path)]) == 2
    assert "babbling_0.csv: channels: missing ['u3']" in capsys.readouterr().err


def test_mfal_learn_keeps_the_weights_when_the_maccepa_plans_fail(recordings, tmp_path, capsys):
    """A MACCEPA solver option that ILQG refuses fails the transfer, not the learning: the
    weights are printed and written, and the exit code says what failed."""
    settings, out = tmp_path / "s.json", tmp_path / "learnt.json"
    settings.write_text(json.dumps({"maccepa_solver_options": {"ilqg": {"bogus": 1}},
                                    "mwal": {"max_iterations": 2}}))
    assert main(["learn", str(recordings), "--settings", str(settings), "--maccepa",
                 "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert "learnt weights" in captured.out and "bogus" in captured.err
    assert "maccepa" not in json.loads(out.read_text())


def test_learn_from_recordings_takes_another_cost_basis(recordings):
    """The pipeline is not tied to the hitting task: a basis of final angle and speed,
    and of effort, learns its own weights (names and size from the basis)."""
    from ocp import CostBasis, eps_abs

    def final_angle(x):
        return eps_abs(x[0] - np.deg2rad(18.4), 0.1)

    def speed(x):
        return x[1] ** 2 / 900

    def effort(x, u, xdot):
        return u[0] ** 2 + u[1] ** 2

    basis = CostBasis(terminal={"angle": final_angle, "speed": speed},
                      running={"effort": effort})
    learnt = learn_from_recordings(load_recordings(recordings, kind="demonstration"),
                                   load_recordings(recordings, kind="babbling"),
                                   ["u1", "u2"], {"mwal": {"max_iterations": 40}},
                                   np.random.default_rng(0), basis=basis)
    assert learnt.features == ("angle", "speed", "effort")
    assert learnt.weights.shape == (3,) and np.isclose(learnt.weights.sum(), 1.0)
    # the expert's features under the new basis, not the hitting basis'
    from mfal import feature_expectations
    np.testing.assert_allclose(learnt.expert_values,
                               feature_expectations(learnt.demonstrations, basis))
    assert learnt.summary()["features"] == ["angle", "speed", "effort"]
    with pytest.raises(TypeError, match="basis: expected a CostBasis"):
        learn_from_recordings([], [], ["u1"], basis="hitting")
