"""A user's own recording files: impacts at any rate and clock, and files that are refused."""

from __future__ import annotations

import numpy as np
import pytest

from mfal import load_demonstrations
from mfal.impact import contact_time
from mfal.preprocessing import impact_time, preprocess_trial
from mfal.recordings import Recording, load_recording, load_recordings, save_recording

T_CONTACT = 0.5013  # between samples at every rate below


def hit(rate, drop=3.0, offset=0.0):
    """Accelerate at 150 rad/s^2 to 22.5 rad/s, lose ``drop`` rad/s at the ball, brake."""
    t = np.arange(int(0.9 * rate)) / rate
    s = np.clip(t - (T_CONTACT - 0.15), 0, None)
    v_ball, q_ball = 150 * 0.15, -1.0 + 0.5 * 150 * 0.15 ** 2
    q = np.where(t < T_CONTACT, -1.0 + 0.5 * 150 * s ** 2,
                 q_ball + (v_ball - drop) * (t - T_CONTACT) - 100 * (t - T_CONTACT) ** 2)
    return Recording(t + offset, q, np.ones((t.size, 1)), ("u1",), rate, "demonstration", "-20")


@pytest.mark.parametrize("rate", [500, 1000, 2000])
@pytest.mark.parametrize("drop", [3.0, 1.0])
def test_a_small_velocity_drop_is_found_at_any_sample_rate(rate, drop):
    # the first estimate is up to 10 ms late for a 1 rad/s drop; the search spans it
    t = impact_time(hit(rate, drop))
    assert abs(t - T_CONTACT) < 1e-6
    x, _, _ = preprocess_trial(hit(rate, drop), ["u1"], 0.02, 0.14)
    assert abs(x[-1, 0] - (-1.0 + 0.5 * 150 * 0.15 ** 2)) < 1e-6


@pytest.mark.parametrize("offset", [1e3, 1e6, 1.7e9])
def test_an_absolute_clock_keeps_the_contact_precise(offset):
    rec = hit(500, offset=offset)
    assert abs(impact_time(rec) - offset - T_CONTACT) < 2e-6  # 1.7e9 s is resolved to 2.4e-7 s
    assert abs(contact_time(rec.time, rec.angle, offset + T_CONTACT + 0.002, 20)
               - offset - T_CONTACT) < 2e-6


def write(path, text):
    path.write_text(text)
    return path


HEAD = "# sample_rate=500\n# kind=babbling\n"
ROWS = "".join(f"{i / 500},{0.01 * i},{0.5},{0.25}\n" for i in range(20))


@pytest.mark.parametrize("text, message", [
    (HEAD + "time,angle,angle,u1\n" + ROWS, r"header: duplicate column\(s\) \['angle'\]"),
    (HEAD + "time,time,angle,u1\n" + ROWS, r"header: duplicate column\(s\) \['time'\]"),
    (HEAD + "# kind=demonstration\ntime,angle,u1,u2\n" + ROWS, "key 'kind' given twice"),
    (HEAD + "time,angle,u1,u2\n# angle_unit=deg\n" + ROWS, "a '#' line after the header"),
    (HEAD + "# angle_units=deg\ntime,angle,u1,u2\n" + ROWS, "looks like a misspelt 'angle_unit'"),
])
def test_csv_headers_and_metadata_that_would_lose_data(tmp_path, text, message):
    with pytest.raises(ValueError, match=message):
        load_recording(write(tmp_path / "r.csv", text))


@pytest.mark.parametrize("name", ["time", "angle", "", "  "])
def test_channel_names_no_file_can_hold_are_refused(name):
    t = np.arange(10) / 500
    with pytest.raises(ValueError, match="channels: names .* are not usable"):
        Recording(t, 0 * t, np.ones((10, 1)), (name,), 500, "babbling")


@pytest.mark.parametrize("name", ["a,b", " u1", 'say "hi"'])
def test_channel_names_csv_cannot_hold_go_to_npz(tmp_path, name):
    t = np.arange(10) / 500
    rec = Recording(t, 0 * t, np.ones((10, 1)), (name,), 500, "babbling")
    with pytest.raises(ValueError, match="cannot be written to CSV"):
        save_recording(rec, tmp_path / "r.csv")
    assert load_recording(save_recording(rec, tmp_path / "r.npz")).channels == (name,)


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_names_and_keys_that_only_resemble_reserved_ones_round_trip(tmp_path, suffix):
    t = np.arange(10) / 500
    meta = {"emg_sample_rate": "2000", "sample_date": "2026-12-17", "sample_rate_hz": "500"}
    rec = Recording(t, 0 * t, np.ones((10, 1)), ("EMG #1",), 500, "babbling", metadata=meta)
    back = load_recording(save_recording(rec, tmp_path / f"r{suffix}"))
    assert back.channels == ("EMG #1",) and back.metadata == meta
    with pytest.raises(ValueError, match=r"variants of\) the reserved \['angle_unit'\]"):
        Recording(t, 0 * t, np.ones((10, 1)), ("u1",), 500, "babbling",
                  metadata={"Angle-Units": "deg"})


def test_a_trial_cut_soon_after_the_ball_is_searched_as_far_as_it_reaches():
    rec = hit(500)
    keep = rec.time <= T_CONTACT + 0.02  # 10 samples after the contact
    short = Recording(rec.time[keep], rec.angle[keep], rec.emg[keep], rec.channels, 500,
                      "demonstration", "-20")
    assert abs(impact_time(short) - T_CONTACT) < 1e-6


@pytest.mark.parametrize("angle, dtype", [(np.array(["a"] * 10), "<U1"),
                                          (np.zeros(10) + 0j, "complex128")])
def test_npz_arrays_that_are_not_real_numbers(tmp_path, angle, dtype):
    np.savez(tmp_path / "r.npz", time=np.arange(10) / 500, angle=angle, emg=np.ones((10, 1)),
             channels=np.array(["u1"]), sample_rate=np.array("500"), kind=np.array("babbling"))
    with pytest.raises(ValueError, match=f"angle: expected real numbers, got dtype {dtype}"):
        load_recording(tmp_path / "r.npz")


def test_loading_one_kind_does_not_judge_the_other(tmp_path):
    t = np.arange(50) / 500
    save_recording(Recording(t, 0 * t, np.ones((50, 2)), ("u1", "u2"), 500, "demonstration",
                             "0"), tmp_path / "demo.csv")
    save_recording(Recording(t[:20], 0 * t[:20], np.ones((20, 3)), ("u1", "u2", "u3"), 500,
                             "babbling"), tmp_path / "babble.csv")
    babble = load_recordings(tmp_path, kind="babbling", channels=["u1", "u3"])
    assert [r.channels for r in babble] == [("u1", "u3")]
    demos = load_recordings(tmp_path, kind="demonstration", min_duration=0.05)
    assert [r.kind for r in demos] == ["demonstration"]
    with pytest.raises(ValueError, match="min_duration: must be non-negative"):
        load_recordings(tmp_path, kind="babbling", min_duration=-1.0)


@pytest.mark.parametrize("text", [
    "# dt=0.02\ntrajectory,step,x0,u0\n0,0,1,1\n0,1,1,\n\n",           # a trailing blank line
    "# dt=0.02\ntrajectory,step,x0,u0\n0,0,1,1\n\n0,1,1,\n",           # one in between
    "# dt=0.02\ntrajectory,step,x0,u0\n0,0,1,1\n0,1,1\n",               # no empty final cell
    "# dt=0.02\ntrajectory,step,x0,u0,\n0,0,1,1,\n0,1,1,,\n",           # trailing commas
])
def test_demonstration_csv_layouts_that_read(tmp_path, text):
    d = load_demonstrations(write(tmp_path / "d.csv", text))
    assert d.x.tolist() == [[[1.0], [1.0]]] and d.u.tolist() == [[[1.0]]]


def test_demonstration_csv_columns_by_index_not_by_order(tmp_path):
    text = "# dt=0.02\ntrajectory,step,x1,x0,u0\n0,0,10,20,1\n0,1,11,21,\n"
    d = load_demonstrations(write(tmp_path / "d.csv", text))
    assert np.array_equal(d.x[0], [[20, 10], [21, 11]]) and np.array_equal(d.u[0], [[1]])


@pytest.mark.parametrize("text, message", [
    ("# dt=0.02\ntrajectory,step,x0,x2,u0\n0,0,1,2,1\n0,1,1,2,\n", "without gaps or repeats"),
    ("# dt=0.02\ntrajectory,step,x0,xnote,u0\n0,0,1,2,1\n0,1,1,2,\n", r"unknown \['xnote'\]"),
    ("# dt=0.02\ntrajectory,step,x0,x0,u0\n0,0,1,2,1\n0,1,1,2,\n", "without gaps or repeats"),
    ("# dt=0.02\ntrajectory,x0,u0\n0,1,1\n0,1,\n", r"missing \['step'\]"),
    ("# dt=20ms\ntrajectory,step,x0,u0\n0,0,1,1\n0,1,1,\n", "dt: not a number of seconds"),
    ("# dt=0.02\ntrajectory,step,x0,u0\n0,0,1,1,7\n0,1,1,\n", "line 3: 5 values, the header"),
    ("# dt=0.02\ntrajectory,step,x0,u0\n0,0,1\n0,1,1,\n", "non-numeric entry"),
])
def test_bad_demonstration_csv(tmp_path, text, message):
    with pytest.raises(ValueError, match=message):
        load_demonstrations(write(tmp_path / "d.csv", text))


def test_bad_demonstration_npz(tmp_path):
    np.savez(tmp_path / "d.npz", x=np.zeros((1, 3, 2)), u=np.zeros((1, 2, 1)), dt=[0.02, 0.02])
    with pytest.raises(ValueError, match=r"dt: expected one number, got shape \(2,\)"):
        load_demonstrations(tmp_path / "d.npz")
    (tmp_path / "e.npz").write_bytes(b"")
    with pytest.raises(ValueError, match="not a readable .npz file"):
        load_demonstrations(tmp_path / "e.npz")
