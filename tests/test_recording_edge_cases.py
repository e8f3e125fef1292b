"""Edge cases of the recordings data path: reserved metadata, exact CSV clocks, empty and
foreign files, second-order velocity at a cut, and errors that name the file."""

import numpy as np
import pytest

from mfal.babbling import split_train_test, transitions_from_recordings
from mfal.demonstrations import Transitions
from mfal.preprocessing import preprocess_trial, velocity
from mfal.recordings import Recording, load_recording, save_recording

RATE = 500.0
T = np.arange(200) / RATE


def _rec(time=T, kind="babbling", **kw):
    angle = kw.pop("angle", np.sin(np.pi * time))
    return Recording(time, angle, np.zeros((time.size, 1)), ("u1",), RATE, kind, **kw)


@pytest.mark.parametrize("key", ["angle_unit", "kind", "sample_rate", "start_label"])
def test_reserved_metadata_is_refused(key):
    # written after the real fields, 'angle_unit=deg' would divide every angle by 57.3 on reload
    with pytest.raises(ValueError, match="metadata.*reserved"):
        _rec(metadata={key: "deg"})


def test_npz_refuses_metadata_named_like_its_arrays(tmp_path):
    with pytest.raises(ValueError, match="metadata.*npz array"):
        save_recording(_rec(metadata={"time": "10:42"}), tmp_path / "a.npz")
    save_recording(_rec(metadata={"time": "10:42"}), tmp_path / "a.csv")  # fine in CSV
    assert load_recording(tmp_path / "a.csv").metadata == {"time": "10:42"}


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_absolute_clock_round_trips_exactly(tmp_path, suffix):
    rec = _rec(time=1.7e9 + T)
    back = load_recording(save_recording(rec, tmp_path / f"r{suffix}"))
    np.testing.assert_array_equal(back.time, rec.time)
    np.testing.assert_array_equal(back.angle, rec.angle)


def test_header_without_rows_and_foreign_npz_name_the_file(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("# sample_rate=500\n# kind=babbling\ntime,angle,u1\n")
    with pytest.raises(ValueError, match="empty.csv: data: no sample rows"):
        load_recording(empty)
    np.save(tmp_path / "plain.npy", np.zeros(3))
    (tmp_path / "plain.npy").rename(tmp_path / "plain.npz")
    with pytest.raises(ValueError, match="plain.npz: not a readable .npz"):
        load_recording(tmp_path / "plain.npz")
    (tmp_path / "text.npz").write_text("not numpy")
    with pytest.raises(ValueError, match="text.npz: not a readable .npz"):
        load_recording(tmp_path / "text.npz")


def test_byte_strings_in_npz_are_decoded(tmp_path):
    np.savez(tmp_path / "b.npz", time=T, angle=np.sin(T), emg=np.zeros((T.size, 1)),
             channels=np.array([b"u1"]), sample_rate=np.array(b"500"),
             kind=np.array(b"babbling"))
    rec = load_recording(tmp_path / "b.npz")
    assert rec.channels == ("u1",) and rec.kind == "babbling"


def test_loader_checks_its_own_arguments(tmp_path):
    path = save_recording(_rec(), tmp_path / "r.csv")
    with pytest.raises(ValueError, match="expected_rate"):
        load_recording(path, expected_rate=float("nan"))
    with pytest.raises(ValueError, match="min_duration"):
        load_recording(path, min_duration=-1.0)


def test_velocity_is_second_order_at_both_ends():
    h = 1.0 / RATE
    q = 3.0 * T**2 - T + 0.5            # exact for a second-order difference
    np.testing.assert_allclose(velocity(q, RATE), 6.0 * T - 1.0, atol=1e-9)
    assert abs(velocity(q, RATE)[-1] - (6.0 * T[-1] - 1.0)) < 1e-9 < 3.0 * h  # not qddot h / 2


def test_preprocessing_and_babbling_errors_name_the_file():
    never = _rec(kind="demonstration", start_label="0", source="data/demo_07.csv",
                 angle=0.1 * np.sin(np.pi * T))
    with pytest.raises(ValueError, match="demo_07.csv: .*never crosses"):
        preprocess_trial(never, ["u1"], 0.02, 0.1, target=0.5, impact="crossing")
    short = _rec(time=T[:12], source="data/babbling_3.csv")
    with pytest.raises(ValueError, match="babbling_3.csv: .*samples"):
        transitions_from_recordings([short], ["u1"], 0.004)


def test_split_accepts_whole_float_counts():
    rng = np.random.default_rng(0)
    x, u = rng.uniform(size=(300, 2)), rng.uniform(size=(300, 1))
    data = Transitions(x, u, x + 0.01, 0.02)
    train, test = split_train_test(data, 90.0, 20.0, rng)
    assert (train.M, test.M) == (90, 20)
