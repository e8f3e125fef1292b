"""Recording format: round trips through CSV and npz, and every bad-file case."""

import numpy as np
import pytest

from mfal.recordings import Recording, load_recording, load_recordings, save_recording

RATE = 500.0


def make_recording(n=300, channels=("u1", "u2", "u3"), kind="demonstration", label="-10"):
    t = np.arange(n) / RATE
    angle = 0.3 * np.sin(2 * np.pi * 2 * t)
    emg = np.column_stack([0.5 + 0.1 * k * np.cos(2 * np.pi * t) for k in range(len(channels))])
    return Recording(t, angle, emg, channels, RATE, kind, label, metadata={"subject": "s01"})


def write_csv(path, meta, header, rows):
    lines = [f"# {k}={v}" for k, v in meta.items()] + [",".join(header)]
    lines += [",".join(str(v) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def good_rows(n=50):
    t = np.arange(n) / RATE
    return [[ti, 0.1 * ti, 0.2, 0.3] for ti in t]


META = {"sample_rate": "500", "kind": "demonstration", "start_label": "0"}
HEADER = ["time", "angle", "u1", "u2"]


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_round_trip_keeps_arrays_and_metadata(tmp_path, suffix):
    rec = make_recording()
    back = load_recording(save_recording(rec, tmp_path / f"trial{suffix}"))
    np.testing.assert_allclose(back.time, rec.time, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(back.angle, rec.angle, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(back.emg, rec.emg, rtol=1e-9, atol=1e-12)
    assert back.channels == ("u1", "u2", "u3")
    assert (back.sample_rate, back.kind, back.start_label) == (500.0, "demonstration", "-10")
    assert back.metadata == {"subject": "s01"}
    assert back.source.endswith(f"trial{suffix}")


def test_channel_selection_and_order(tmp_path):
    path = save_recording(make_recording(), tmp_path / "trial.csv")
    rec = load_recording(path, channels=["u3", "u1"])
    full = load_recording(path)
    assert rec.channels == ("u3", "u1")
    np.testing.assert_array_equal(rec.emg, full.emg[:, [2, 0]])


def test_degrees_are_converted(tmp_path):
    path = write_csv(tmp_path / "deg.csv", {**META, "angle_unit": "deg"}, HEADER,
                     [[i / RATE, 90.0, 0.1, 0.2] for i in range(20)])
    assert load_recording(path).angle[0] == pytest.approx(np.pi / 2)


def test_load_directory_sorted_and_filtered_by_kind(tmp_path):
    save_recording(make_recording(label="0"), tmp_path / "b.csv")
    save_recording(make_recording(kind="babbling", label=""), tmp_path / "a.npz")
    (tmp_path / "notes.txt").write_text("not a recording")
    recs = load_recordings(tmp_path)
    assert [r.kind for r in recs] == ["babbling", "demonstration"]
    assert [r.kind for r in load_recordings(tmp_path, kind="babbling")] == ["babbling"]


def _error(path, **kw):
    with pytest.raises(ValueError) as info:
        load_recording(path, **kw)
    message = str(info.value)
    assert str(path) in message
    return message


def test_non_monotonic_time(tmp_path):
    rows = good_rows()
    rows[10][0], rows[11][0] = rows[11][0], rows[10][0]
    msg = _error(write_csv(tmp_path / "t.csv", META, HEADER, rows))
    assert "time" in msg and "not strictly increasing at sample 11" in msg


def test_irregular_time(tmp_path):
    rows = good_rows()
    for r in rows[20:]:
        r[0] += 0.5 / RATE   # one dropped half-interval
    msg = _error(write_csv(tmp_path / "t.csv", META, HEADER, rows))
    assert "time: irregular sampling" in msg and "sample 20" in msg


@pytest.mark.parametrize("column, value, field", [(1, "nan", "angle"), (2, "inf", "emg"),
                                                   (3, "-inf", "emg"), (0, "nan", "time")])
def test_nan_and_inf(tmp_path, column, value, field):
    rows = good_rows()
    rows[7][column] = value
    msg = _error(write_csv(tmp_path / "bad.csv", META, HEADER, rows))
    assert f"{field}: 1 NaN or inf value(s), first at sample 7" in msg


def test_nan_in_npz(tmp_path):
    rec = make_recording()
    path = tmp_path / "bad.npz"
    emg = rec.emg.copy()
    emg[3, 1] = np.nan
    np.savez(path, time=rec.time, angle=rec.angle, emg=emg, channels=np.array(rec.channels),
             sample_rate=np.array("500"), kind=np.array("babbling"))
    assert "emg: 1 NaN or inf" in _error(path)


def test_missing_channels(tmp_path):
    path = save_recording(make_recording(), tmp_path / "trial.csv")
    msg = _error(path, channels=["u1", "u4"])
    assert "channels: missing ['u4']" in msg


def test_missing_angle_column(tmp_path):
    path = write_csv(tmp_path / "a.csv", META, ["time", "u1", "u2", "u3"], good_rows())
    assert "angle: column missing" in _error(path)


def test_wrong_sample_rate(tmp_path):
    path = save_recording(make_recording(), tmp_path / "trial.csv")
    assert "sample_rate: 500 Hz, expected 1000 Hz" in _error(path, expected_rate=1000.0)
    # Declared rate contradicted by the time column.
    lying = write_csv(tmp_path / "lie.csv", {**META, "sample_rate": "1000"}, HEADER, good_rows())
    assert "declared 1000 Hz but the time column runs at 500 Hz" in _error(lying)


def test_trial_too_short(tmp_path):
    path = save_recording(make_recording(n=100), tmp_path / "short.csv")
    assert "shorter than the required 0.5 s" in _error(path, min_duration=0.5)


@pytest.mark.parametrize("meta, text", [
    ({"kind": "demonstration", "start_label": "0"}, "sample_rate: missing"),
    ({"sample_rate": "500", "start_label": "0"}, "kind: missing"),
    ({"sample_rate": "fast", "kind": "babbling"}, "sample_rate: not a number"),
    ({"sample_rate": "500", "kind": "walking"}, "kind: must be one of"),
    ({"sample_rate": "500", "kind": "demonstration"}, "start_label: required"),
    ({**META, "angle_unit": "grad"}, "angle_unit: must be"),
])
def test_bad_metadata(tmp_path, meta, text):
    assert text in _error(write_csv(tmp_path / "m.csv", meta, HEADER, good_rows()))


def test_ragged_row_and_unknown_suffix(tmp_path):
    rows = good_rows()
    rows[4] = rows[4][:3]
    assert "data: unreadable row" in _error(write_csv(tmp_path / "r.csv", META, HEADER, rows))
    other = tmp_path / "trial.txt"
    other.write_text("x")
    assert "unknown extension" in _error(other)
