"""Each preprocessing step on a signal with a known answer."""

import numpy as np
import pytest

from mfal.preprocessing import (
    Smoothing,
    average_trials,
    demonstrations_from_recordings,
    detect_impact,
    interval_means,
    preprocess_trial,
    smooth,
    sorted_labels,
    velocity,
    window_means,
)
from mfal.recordings import Recording

RATE = 500.0


def test_filtered_sine_keeps_band_and_removes_noise():
    t = np.arange(2000) / RATE
    slow = np.sin(2 * np.pi * 3.0 * t)
    fast = 0.5 * np.sin(2 * np.pi * 120.0 * t)
    inner = slice(200, -200)    # away from the filter's edge transients
    # Forward-backward order 4 at 20 Hz: |H|^2 = 1 / (1 + (f / 20)^8).
    # In band (3 Hz): 1 - 2.6e-7, and zero phase, so the sine comes through unchanged.
    np.testing.assert_allclose(smooth(slow, RATE, 20.0, 4)[inner], slow[inner], atol=1e-5)
    # Out of band (120 Hz): |H|^2 = 6.0e-7, so 0.5 -> 3.0e-7.
    assert np.abs(smooth(fast, RATE, 20.0, 4)[inner]).max() < 1e-6
    both = smooth(slow + fast, RATE, 20.0, 4)
    np.testing.assert_allclose(both[inner], slow[inner], atol=2e-5)


def test_smooth_rejects_bad_settings():
    with pytest.raises(ValueError, match="cutoff: must lie in"):
        smooth(np.zeros(100), RATE, cutoff=250.0)
    with pytest.raises(ValueError, match="order: must be a positive integer"):
        smooth(np.zeros(100), RATE, cutoff=20.0, order=0)
    with pytest.raises(ValueError, match="signal: 10 samples"):
        smooth(np.zeros(10), RATE, cutoff=20.0)


@pytest.mark.parametrize("method", ["gradient", "savgol"])
def test_velocity_of_a_sine(method):
    t = np.arange(1000) / RATE
    qd = velocity(np.sin(2 * np.pi * 2.0 * t), RATE, method)
    exact = 2 * np.pi * 2.0 * np.cos(2 * np.pi * 2.0 * t)
    # Central differences: relative error (w h)^2 / 6 = 1.0e-4; cubic Savitzky-Golay smaller.
    np.testing.assert_allclose(qd[5:-5], exact[5:-5], atol=1.2e-4 * 4 * np.pi)


def test_impact_detection_methods():
    t = np.arange(200) / RATE
    ramp = 2.0 * (t - 0.1)          # crosses 0.05 rad at t = 0.125 s, between samples
    assert detect_impact(t, ramp, np.gradient(ramp, t), "crossing", 0.05) == pytest.approx(
        0.125, abs=1e-12)
    bump = 3.0 - 400.0 * (t - 0.2011) ** 2   # peak between samples, exact for a parabola
    assert detect_impact(t, bump, bump, "peak_velocity") == pytest.approx(0.2011, abs=1e-9)
    # A velocity step smoothed symmetrically: the strongest deceleration sits at the step.
    qd = smooth(np.where(t < 0.2, 20.0, 8.0), RATE, 50.0)
    assert detect_impact(t, np.cumsum(qd) / RATE, qd, "deceleration") == pytest.approx(
        0.199, abs=2e-4)   # the step lies between samples 99 and 100 (0.198 .. 0.200 s)
    with pytest.raises(ValueError, match="never crosses the target"):
        detect_impact(t, ramp, ramp, "crossing", 5.0)
    with pytest.raises(ValueError, match="needs a target"):
        detect_impact(t, ramp, ramp, "crossing")


def test_window_means_are_exact_for_linear_signals():
    t = np.arange(101) / RATE
    sig = np.column_stack([3.0 + 2.0 * t, -t])
    edges = np.array([0.0113, 0.05, 0.0931, 0.2])
    means = interval_means(t, sig, edges)
    mid = 0.5 * (edges[1:] + edges[:-1])
    np.testing.assert_allclose(means, np.column_stack([3 + 2 * mid, -mid]), atol=1e-12)
    with pytest.raises(ValueError, match="^ends: every window must end after it starts"):
        window_means(t, sig, [0.1], [0.05])


def hit_trial(rest, label="0", impact_angle=0.3, T=0.2, shift=0.0, n_after=150):
    """A smooth hit that rests, rises to ``impact_angle`` at ``rest + T``, then stops."""
    n = int(rest * RATE) + int(T * RATE) + n_after
    t = np.arange(n) / RATE
    s = np.clip((t - rest - shift) / T, 0, None)
    # Smoothstep rise; past the impact the paddle stays at impact_angle.
    rise = np.where(s <= 1, s ** 3 * (10 - 15 * s + 6 * s ** 2), 1.0)
    angle = -0.2 + (impact_angle + 0.2) * rise
    emg = np.column_stack([0.2 + 0.5 * np.exp(-((t - rest - shift - 0.1) / 0.05) ** 2),
                           0.1 + 0.3 * np.clip(s, 0, 1)])
    return Recording(t, angle, emg, ("u1", "u2"), RATE, "demonstration", label)


def test_shifted_impact_is_realigned_exactly():
    T, dt = 0.2, 0.02
    kw = dict(channels=["u1", "u2"], dt=dt, T=T, target=0.25, impact="crossing")
    ref_x, ref_u, t0 = preprocess_trial(hit_trial(0.3), **kw)
    for rest in (0.35, 0.5):   # whole-sample shifts: identical numbers
        x, u, ti = preprocess_trial(hit_trial(rest), **kw)
        assert ti - t0 == pytest.approx(rest - 0.3, abs=1e-9)
        np.testing.assert_allclose(x, ref_x, atol=1e-9)
        np.testing.assert_allclose(u, ref_u, atol=1e-9)
    # A shift by 0.37 samples: realigned to interpolation accuracy.
    x, u, ti = preprocess_trial(hit_trial(0.3, shift=0.37 / RATE), **kw)
    assert ti - t0 == pytest.approx(0.37 / RATE, abs=2e-6)
    np.testing.assert_allclose(x[:, 0], ref_x[:, 0], atol=2e-4)
    np.testing.assert_allclose(u, ref_u, atol=2e-3)
    # The crossing lands exactly on the last grid point.
    assert x[-1, 0] == pytest.approx(0.25, abs=5e-4)


def test_trial_too_short_for_the_horizon():
    with pytest.raises(ValueError, match="too short for the horizon"):
        preprocess_trial(hit_trial(0.3), ["u1"], dt=0.02, T=0.5, target=0.25,
                         impact="crossing")
    with pytest.raises(ValueError, match="not a whole number of control periods"):
        preprocess_trial(hit_trial(0.3), ["u1"], dt=0.03, T=0.2, target=0.25)


def test_known_average():
    x = np.zeros((4, 3, 2))
    x[:, :, 0] = np.array([1.0, 3.0, 10.0, 20.0])[:, None]
    u = x[:, :-1, :1] * 2
    mean_x, mean_u, order = average_trials(x, u, ["0", "0", "-10", "-10"])
    assert order == ["0", "-10"]
    np.testing.assert_allclose(mean_x[:, :, 0], [[2.0] * 3, [15.0] * 3])
    np.testing.assert_allclose(mean_u[:, :, 0], [[4.0] * 2, [30.0] * 2])
    assert sorted_labels(["b", "a", "b"]) == ["a", "b"]


def test_demonstrations_from_recordings_averages_per_start():
    # Two trials per start, shifted in time, with EMG gains 0.9 and 1.1: the mean is the
    # unscaled trial (filters and resampling are linear in the EMG).
    recs, kw = [], dict(dt=0.02, T=0.2, target=0.25, impact="crossing")
    for label, rest in (("0", 0.3), ("-10", 0.4)):
        base = hit_trial(rest, label)
        for gain, extra in ((0.9, 0), (1.1, 7)):
            r = hit_trial(rest + extra / RATE, label)
            recs.append(Recording(r.time, r.angle, r.emg * gain, r.channels, RATE,
                                  "demonstration", label))
    demos, labels = demonstrations_from_recordings(recs, ["u2", "u1"], return_labels=True, **kw)
    ref_x, ref_u, _ = preprocess_trial(base, ["u2", "u1"], **kw)
    assert labels == ["0", "-10"] and demos.x.shape == (2, 11, 2) and demos.u.shape == (2, 10, 2)
    np.testing.assert_allclose(demos.u[1], ref_u, atol=1e-9)
    np.testing.assert_allclose(demos.x[1], ref_x, atol=1e-9)
    with pytest.raises(ValueError, match="kind: expected a demonstration"):
        bab = Recording(base.time, base.angle, base.emg, base.channels, RATE, "babbling")
        demonstrations_from_recordings([bab], ["u1"], **kw)


def test_cut_at_impact_keeps_the_velocity_before_a_ball_impact():
    # Constant velocity 2 rad/s that drops to 0.5 rad/s at the impact (t = 0.3 s).
    t = np.arange(400) / RATE
    qd_true = np.where(t < 0.3 - 1e-9, 2.0, 0.5)
    angle = np.concatenate([[0.0], np.cumsum(qd_true[:-1]) / RATE])
    rec = Recording(t, angle, np.ones((400, 1)), ("u1",), RATE, "demonstration", "0")
    kw = dict(channels=["u1"], dt=0.02, T=0.1, smoothing=Smoothing(), impact="deceleration")
    x_cut, _, ti = preprocess_trial(rec, **kw)
    x_blur, _, _ = preprocess_trial(rec, cut_at_impact=False, **kw)
    assert ti == pytest.approx(0.3, abs=1e-3)
    assert x_cut[-1, 1] == pytest.approx(2.0, abs=0.02)
    assert abs(x_blur[-1, 1] - 2.0) > 0.5      # the mean of before and after


def test_quadratic_edges_pass_a_parabola_unchanged():
    # |H|^2 of a Butterworth filter is flat to order 2n at 0 Hz, so a zero-phase pass keeps
    # polynomials; quadratic padding keeps them up to the ends, odd reflection does not.
    t = np.arange(200) / RATE
    parabola = 0.1 + 2.0 * t - 30.0 * t ** 2
    # (What remains is the filter's start-up transient, decayed over the 6-period pad.)
    np.testing.assert_allclose(smooth(parabola, RATE, 50.0, edge="quadratic"), parabola,
                               atol=1e-7)
    odd = smooth(parabola, RATE, 50.0, edge="odd")
    assert np.abs(odd - parabola)[-3:].max() > 1e-4
    with pytest.raises(ValueError, match="^edge: must be 'odd' or 'quadratic', got 'mirror'"):
        smooth(parabola, RATE, 50.0, edge="mirror")
