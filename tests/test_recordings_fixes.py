"""Regression tests for three defects of the recordings data path.

1. Start labels equal as numbers ("-20", "-20.0", " -20 ") formed separate groups.
2. ``smooth`` errors called every signal ``signal``, and cut-offs above Nyquist were
   reported as ``cutoff`` without saying which one.
3. Impact timing: the strongest deceleration of a smoothed velocity step is late when
   the acceleration changes at the contact, and the maximum of a velocity smoothed
   across the contact can be the filter's overshoot before the velocity drop.
"""

import numpy as np
import pytest

from mfal.babbling import transitions_from_recordings
from mfal.impact import contact_time, detect_impact
from mfal.preprocessing import (
    Smoothing,
    average_trials,
    demonstrations_from_recordings,
    impact_time,
    label_key,
    preprocess_trial,
    smooth,
    smoothed_signals,
    sorted_labels,
)
from mfal.recordings import Recording, load_recording, save_recording

RATE = 500.0


# --- 1. start labels ----------------------------------------------------------------

def test_labels_equal_as_numbers_are_one_start():
    x = np.zeros((6, 3, 2))
    x[:, :, 0] = np.array([1.0, 3.0, 8.0, 5.0, 10.0, 30.0])[:, None]
    u = 2.0 * x[:, :-1, :1]
    labels = ["-20", "-20.0", " -20 ", "0", "10", "1e1"]
    mean_x, mean_u, order = average_trials(x, u, labels)
    # first spelling seen, stripped; numbers descending (the old code made 6 groups)
    assert order == ["10", "0", "-20"]
    np.testing.assert_allclose(mean_x[:, 0, 0], [20.0, 5.0, 4.0])
    np.testing.assert_allclose(mean_u[:, 0, 0], [40.0, 10.0, 8.0])
    assert label_key(" -0.0") == label_key("0") == 0.0


def test_text_labels_group_by_stripped_text():
    assert sorted_labels(["left ", "left", "Left", " right"]) == ["Left", "left", "right"]
    # non-finite "numbers" are text; a mixed set is alphabetical
    assert label_key("nan") == "nan" and label_key(" inf ") == "inf"
    assert sorted_labels(["nan", "0", "nan", "0.0"]) == ["0", "nan"]
    _, _, order = average_trials(np.ones((3, 2, 1)), np.ones((3, 1, 1)), ["a", " a", "b"])
    assert order == ["a", "b"]
    with pytest.raises(ValueError, match="labels: 2 labels for 3 state"):
        average_trials(np.ones((3, 2, 1)), np.ones((3, 1, 1)), ["a", "b"])


def _hit(rest, label, n_after=150, gain=1.0):
    """A smoothstep rise over 0.2 s after ``rest`` s, crossing 0.25 rad on the way."""
    n = int(rest * RATE) + 100 + n_after
    t = np.arange(n) / RATE
    s = np.clip((t - rest) / 0.2, 0, 1)
    angle = -0.2 + 0.5 * s ** 3 * (10 - 15 * s + 6 * s ** 2)
    emg = gain * np.column_stack([0.2 + 0.3 * s])
    return Recording(t, angle, emg, ("u1",), RATE, "demonstration", label)


def test_labels_through_files_and_the_pipeline(tmp_path):
    t = np.arange(50) / RATE
    rec = Recording(t, t, np.zeros((50, 1)), ("u1",), RATE, "demonstration", " -20 ")
    assert rec.start_label == "-20"
    for suffix in ("csv", "npz"):   # .npz kept the spaces before
        assert load_recording(save_recording(rec, tmp_path / f"a.{suffix}")).start_label == "-20"
    with pytest.raises(ValueError, match="start_label: required"):
        Recording(t, t, np.zeros((50, 1)), ("u1",), RATE, "demonstration", "   ")
    # Two trials of one start written as -20 and -20.0, EMG gains 0.8 and 1.2: one mean.
    paths = []
    for name, label, gain in (("a", "-20", 0.8), ("b", "-20.0", 1.2), ("c", "10", 1.0)):
        paths.append(save_recording(_hit(0.3, label, gain=gain), tmp_path / f"{name}.csv"))
    recs = [load_recording(p) for p in paths]
    kw = dict(dt=0.02, T=0.1, target=0.25, impact="crossing")
    demos, labels = demonstrations_from_recordings(recs, ["u1"], return_labels=True, **kw)
    assert labels == ["10", "-20"] and demos.x.shape == (2, 6, 2)
    _, ref_u, _ = preprocess_trial(recs[2], ["u1"], **kw)   # gain 1: the mean of 0.8 and 1.2
    np.testing.assert_allclose(demos.u[1], ref_u, atol=1e-12)


# --- 2. smoothing errors --------------------------------------------------------------

def test_smooth_errors_name_the_signal_and_the_problem():
    with pytest.raises(ValueError, match=r"angle: 10 samples, too short for the 20 Hz "
                                         r"low-pass with edge='quadratic', which needs more "
                                         r"than 25 \(one cut-off period at 500 Hz\)"):
        smooth(np.zeros(10), RATE, 20.0, name="angle")
    with pytest.raises(ValueError, match=r"more than 150 \(six cut-off periods"):
        smooth(np.zeros(100), RATE, 20.0, edge="odd", name="angle")
    emg = np.zeros((100, 2))
    emg[50, 1] = np.inf
    with pytest.raises(ValueError, match="channel 'u2': 1 NaN or inf value.*first at sample 50"):
        smooth(emg, RATE, 20.0, name=("u1", "u2"))
    with pytest.raises(ValueError, match="signal: 50 NaN or inf"):   # was silently all NaN
        smooth(np.array([0.0, np.nan] * 50), RATE, 20.0)


@pytest.mark.parametrize("kw, message", [
    (dict(angle_cutoff=-1.0), "angle_cutoff: must be a positive"),
    (dict(order=0), "order: must be a positive integer"),
    (dict(savgol_window=4), "savgol_window: must be an odd integer >= 5"),
    (dict(velocity="spline"), "velocity: must be"),
    (dict(edge="mirror"), "edge: must be"),
])
def test_smoothing_settings_are_checked_by_field(kw, message):
    with pytest.raises(ValueError, match=message):
        Smoothing(**kw)


def _kinked(n, contact_sample, channels=("u1",)):
    """Velocity 2 rad/s dropping to 0.5 rad/s at ``contact_sample``."""
    t = np.arange(n) / RATE
    qd = np.where(np.arange(n) < contact_sample, 2.0, 0.5)
    angle = np.concatenate([[0.0], np.cumsum(qd[:-1]) / RATE])
    return Recording(t, angle, np.ones((n, len(channels))), channels, RATE, "demonstration",
                     "0", "data/demo_6.csv")


def test_pipeline_errors_name_the_trial_field_and_channel():
    rec = _kinked(400, 60)
    with pytest.raises(ValueError, match="data/demo_6.csv: smoothing.emg_cutoff: 300 Hz must "
                                         "lie below the Nyquist frequency 250 Hz"):
        preprocess_trial(rec, ["u1"], 0.02, 0.1, smoothing=Smoothing(emg_cutoff=300.0))
    # The EMG at 5 Hz needs 100 samples; 61 lie up to the impact at 0.12 s.
    with pytest.raises(ValueError, match=r"data/demo_6.csv: time: too few samples before the "
                                         r"impact at 0.12 s \(channels \['u1'\]: 61 samples, "
                                         r"too short for the 5 Hz low-pass"):
        preprocess_trial(rec, ["u1"], 0.02, 0.1, smoothing=Smoothing(emg_cutoff=5.0))
    bab = Recording(np.arange(12) / RATE, np.zeros(12), np.ones((12, 1)), ("u1",), RATE,
                    "babbling", "", "data/babbling_0.csv")
    with pytest.raises(ValueError, match="data/babbling_0.csv: angle: 12 samples, too short"):
        transitions_from_recordings([bab], ["u1"], 0.02)
    q, qd, emg = smoothed_signals(rec, Smoothing())
    assert q.shape == qd.shape == (400,) and emg.shape == (400, 1)
    # the 50 Hz low-pass rounds the velocity kink at sample 60 (q off by 1.5e-3 there);
    # 20 samples from it, measured: q within 1.1e-5 of the angle, qd within 2.8e-3
    away = np.abs(np.arange(400) - 60) >= 20
    np.testing.assert_allclose(q[away], rec.angle[away], rtol=0, atol=1e-4)
    np.testing.assert_allclose(qd[away], np.where(np.arange(400) < 60, 2.0, 0.5)[away],
                               rtol=0, atol=0.03)
    np.testing.assert_allclose(emg, 1.0, rtol=0, atol=1e-12)  # a constant passes (4e-16)


# --- 3. impact timing ------------------------------------------------------------------

def _hit_at(contact, before, after, n=300):
    """Angle whose velocity is the polynomial ``before`` (coefficients in s = t - contact)
    up to the contact and ``after`` from it: a velocity step, the angle continuous."""
    t = np.arange(n) / RATE
    s = t - contact
    qb, qa = (np.polynomial.Polynomial(c).integ() for c in (before, after))
    return Recording(t, np.where(s < 0, qb(s), qa(s)), np.ones((n, 1)), ("u1",), RATE,
                     "demonstration", "0")


@pytest.mark.parametrize("fraction", [0.0, 0.37, 0.81])
def test_deceleration_finds_the_contact_when_the_acceleration_changes(fraction):
    # Accelerating at 600 rad/s^2 into the ball, 24 -> 9.6 rad/s, then braking at 200:
    # the strongest deceleration of the 50 Hz smoothing lies (600 + 200) s^2 / 14.4 late.
    contact = (150 + fraction) / RATE
    rec = _hit_at(contact, [24.0, 600.0], [9.6, -200.0])
    q, qd, _ = smoothed_signals(rec, Smoothing())
    assert detect_impact(rec.time, q, qd) - contact == pytest.approx(1.53e-3, abs=0.05e-3)
    assert abs(impact_time(rec) - contact) < 1e-6      # the old pipeline: 1.5 ms late
    x, _, t_impact = preprocess_trial(rec, ["u1"], 0.02, 0.1)
    assert t_impact == impact_time(rec)
    assert x[-1, 1] == pytest.approx(24.0, abs=0.01)   # the velocity just before the ball
    # jerk either side: the cubic pieces of the contact fit are still exact
    rec = _hit_at(contact, [24.0, 600.0, -5000.0], [9.6, -200.0, 1000.0])
    assert abs(impact_time(rec) - contact) < 1e-6


@pytest.mark.parametrize("fraction", [0.0, 0.37])
def test_peak_velocity_is_the_largest_velocity_before_the_contact(fraction):
    contact = (150 + fraction) / RATE
    # Still accelerating at the contact: the peak is the contact (old code: 6.4 ms early,
    # the filter's spread of the velocity drop).
    rec = _hit_at(contact, [24.0, 600.0], [9.6, -200.0])
    assert abs(impact_time(rec, method="peak_velocity") - contact) < 1e-6
    # Slowing before the ball: v = 25 - 3000 (s + 0.024)^2 peaks 24 ms before the contact.
    # (Old code: 12.8-13.1 ms late, at the filter's overshoot before the velocity drop.)
    peak = contact - 0.024
    rec = _hit_at(contact, [25.0 - 3000 * 0.024 ** 2, -2 * 3000 * 0.024, -3000.0], [9.0, -200.0])
    assert abs(impact_time(rec, method="peak_velocity") - peak) < 0.3e-3
    assert abs(impact_time(rec) - contact) < 1e-6
    x, _, t_impact = preprocess_trial(rec, ["u1"], 0.02, 0.1, impact="peak_velocity")
    assert abs(t_impact - peak) < 0.3e-3 and x[-1, 1] == pytest.approx(25.0, abs=0.01)


def test_contact_fit_needs_samples_on_both_sides():
    rec = _kinked(400, 150)
    assert contact_time(rec.time, rec.angle, 0.301, half_width=20) == pytest.approx(0.3, abs=1e-8)
    with pytest.raises(ValueError, match="contact fit needs 7 samples either side of the "
                                         "impact at 0.79 s; the trial has 395 before and 4"):
        contact_time(rec.time, rec.angle, 0.79, half_width=20)
    with pytest.raises(ValueError, match="half_width: must be an integer >= search"):
        contact_time(rec.time, rec.angle, 0.3, half_width=5)
    with pytest.raises(ValueError, match="impact: method must be"):
        impact_time(rec, method="onset")
