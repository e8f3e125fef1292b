"""The paper's preprocessing of recorded demonstrations (Section IV-B).

(i) zero-phase Butterworth smoothing of angle and EMG, velocity from the smoothed
angle, (ii) detection of the impact time and temporal alignment of every trial so
that its impact falls at the task duration ``T``, then trimming to ``[0, T]`` and
resampling to the control period ``dt``, and finally averaging of the trials of each
start position into the ``K`` mean demonstrations ``eD`` with ``x = (q, qdot)`` and
``u`` the chosen EMG channels.

Step (i) lives in :mod:`mfal.smoothing` (re-exported here).

Resampling: alignment puts the control grid at sub-sample offsets, so states are
interpolated at the grid points and each control is the exact mean of the (linearly
interpolated) EMG over its control interval, matching a zero-order-hold control.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike
from scipy.integrate import cumulative_trapezoid

from .demonstrations import Demonstrations, check_real
from .impact import contact_time, detect_impact, peak_time
from .recordings import Recording, label_key
from .smoothing import Smoothing, smooth, smoothed_signals, velocity

__all__ = [
    "Smoothing",
    "average_trials",
    "demonstrations_from_recordings",
    "detect_impact",
    "impact_time",
    "interval_means",
    "label_key",
    "preprocess_trial",
    "resample_window",
    "smooth",
    "smoothed_signals",
    "sorted_labels",
    "velocity",
    "window_means",
]


# Samples this close [sampling periods] after the fitted contact (accurate to ~1e-6 of a
# sample) hold the contact state itself and stay in a trial cut at the impact.
_AT_CONTACT = 1e-3


def window_means(time: ArrayLike, signal: ArrayLike, starts: ArrayLike,
                 ends: ArrayLike) -> np.ndarray:
    """Mean of the linearly interpolated ``signal`` (n, c) over each ``[starts[k], ends[k]]``.

    Exact for the piecewise-linear interpolant: the integral up to a point between two
    samples is the cumulative trapezoid plus the quadratic part of the last interval.
    """
    time = np.asarray(time, dtype=float)
    signal = np.asarray(signal, dtype=float)
    starts, ends = np.asarray(starts, dtype=float), np.asarray(ends, dtype=float)
    if np.any(ends <= starts):
        raise ValueError("ends: every window must end after it starts")
    if np.any(starts < time[0] - 1e-12) or np.any(ends > time[-1] + 1e-12):
        raise ValueError("starts, ends: windows must lie within the sampled time")
    integral = cumulative_trapezoid(signal, time, axis=0, initial=0.0)
    slope = np.diff(signal, axis=0) / np.diff(time)[:, None]

    def integral_at(points):
        i = np.clip(np.searchsorted(time, points, side="right") - 1, 0, time.size - 2)
        tau = (points - time[i])[:, None]
        return integral[i] + signal[i] * tau + 0.5 * slope[i] * tau ** 2

    return (integral_at(ends) - integral_at(starts)) / (ends - starts)[:, None]


def interval_means(time: ArrayLike, signal: ArrayLike, edges: ArrayLike) -> np.ndarray:
    """Mean of the linearly interpolated ``signal`` (n, c) over each ``[edges[k], edges[k+1]]``."""
    edges = np.asarray(edges, dtype=float)
    return window_means(time, signal, edges[:-1], edges[1:])


def resample_window(time: ArrayLike, angle: ArrayLike, qdot: ArrayLike, emg: ArrayLike,
                    start: float, dt: float, steps: int,
                    source: str = "<memory>") -> tuple[np.ndarray, np.ndarray]:
    """States (steps+1, 2) at ``start + k dt`` and interval-mean controls (steps, c)."""
    grid = start + dt * np.arange(steps + 1)
    if grid[0] < time[0] - 1e-9 or grid[-1] > time[-1] + 1e-9:
        raise ValueError(f"{source}: time: the window {grid[0]:.4g}..{grid[-1]:.4g} s does not "
                         f"fit in the trial ({time[0]:.4g}..{time[-1]:.4g} s); the trial is "
                         f"too short for the horizon")
    x = np.column_stack([np.interp(grid, time, angle), np.interp(grid, time, qdot)])
    return x, interval_means(time, emg, grid)


def _until(rec: Recording, t_cut: float) -> Recording:
    """The trial's samples up to the contact at ``t_cut`` (and the one at it)."""
    keep = int(np.searchsorted(rec.time, t_cut + _AT_CONTACT / rec.sample_rate, side="right"))
    return Recording(rec.time[:keep], rec.angle[:keep], rec.emg[:keep], rec.channels,
                     rec.sample_rate, rec.kind, rec.start_label, rec.source, rec.metadata)


def _impact_times(rec: Recording, smoothing: Smoothing, method: str, target: float | None,
                  q: np.ndarray, qd: np.ndarray) -> tuple[float, float]:
    """``(t_impact, t_contact)``: the alignment time and the ball's contact (cut) time."""
    if method == "crossing":
        t = detect_impact(rec.time, q, qd, method, target)
        return t, t
    if method not in ("deceleration", "peak_velocity"):
        raise ValueError(f"impact: method must be 'crossing', 'peak_velocity' or "
                         f"'deceleration', got {method!r}")
    guess = detect_impact(rec.time, q, qd, "deceleration")
    # the guess is late by up to ~(a_before - a_after) s^2 / dv (detect_impact): 10 ms
    # for a 1 rad/s drop, so the search spans half a cut-off period, not a few samples
    period = int(np.ceil(rec.sample_rate / smoothing.angle_cutoff))
    i = int(np.argmin(np.abs(rec.time - guess)))
    room = min(i, rec.time.size - 1 - i) - 4  # each split keeps a cubic's 4 samples a side
    search = max(3, min(-(-period // 2), room))  # a trial cut soon after the ball: narrower
    contact = contact_time(rec.time, rec.angle, guess, half_width=max(2 * period, search + 5),
                           search=search)
    if method == "deceleration":
        return contact, contact
    # The maximum velocity before the contact, on the trial smoothed up to the contact:
    # across it the filter's overshoot before the velocity drop would be the maximum.
    head = _until(rec.select([]), contact)
    keep = head.time.size
    try:
        _, head_qd, _ = smoothed_signals(head, smoothing)
    except ValueError as err:
        raise ValueError(f"time: too few samples before the contact at {contact:.4g} s "
                         f"({err})") from None
    if int(np.argmax(head_qd)) == keep - 1:  # still accelerating at the contact
        return contact, contact
    return peak_time(head.time, head_qd), contact


def impact_time(recording: Recording, smoothing: Smoothing = Smoothing(),
                method: str = "deceleration", target: float | None = None) -> float:
    """Impact time [s] of one trial, as :func:`preprocess_trial` aligns it.

    ``"deceleration"``: the ball's contact, the step in velocity: the strongest
    deceleration of the smoothed velocity refined by :func:`mfal.impact.contact_time`
    on the raw angle, two angle cut-off periods either side, searched within half a
    period of it, or at least 3 samples (the strongest deceleration alone is late by
    ``(a_before - a_after) s^2 / dv``, see :func:`detect_impact`: 10 ms for a 1 rad/s
    drop at 50 Hz).  A trial that ends sooner after the estimate is searched as far as
    it reaches; one with fewer than 7 samples after it is refused.
    ``"peak_velocity"``: the largest velocity before that contact, on the angle smoothed
    up to the contact.  It is the contact only if the paddle still accelerates there; a
    paddle slowing before the ball peaks earlier (the simulated expert 23-25 ms early).
    ``"crossing"``: the first upward crossing of ``target`` [rad] by the smoothed angle.
    All three assume that the hit swings the angle upwards (positive velocity, as the
    hitting basis's ``velocity = -qdot(T)`` does); record a downward hit with the angle's
    sign flipped.  Nothing here can tell the swing's direction reliably: after the ball,
    a braking wrist can turn faster the other way than it hit.
    """
    try:
        q, qd, _ = smoothed_signals(recording.select([]), smoothing)
        return _impact_times(recording, smoothing, method, target, q, qd)[0]
    except ValueError as err:
        raise ValueError(f"{recording.source}: {err}") from None


def preprocess_trial(recording: Recording, channels: Sequence[str], dt: float, T: float,
                     target: float | None = None, smoothing: Smoothing = Smoothing(),
                     impact: str = "deceleration",
                     cut_at_impact: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """One demonstration trial -> ``(x (N+1, 2), u (N, c), impact_time)``.

    The impact (see :func:`impact_time` for what each ``impact`` method estimates;
    ``target`` is the crossing angle) is placed at ``T``: the window is
    ``[t_impact - T, t_impact]`` with ``N = round(T / dt)`` steps.  ``T`` must be a
    whole number of control periods.

    With ``cut_at_impact`` the raw trial is cut at the ball's contact (the crossing time
    for ``"crossing"``) and smoothed again before resampling: the impact is a step in
    velocity, and a zero-phase filter across it would report the mean of the velocities
    before and after as ``qdot(T)``.  The state at the cut (at most one sample past the
    last sample kept) is extrapolated from the last sample with its acceleration.
    """
    steps = _steps(dt, T)
    if target is not None:
        check_real("target", target, need="must be a finite angle [rad] or None")
    rec = recording.select(channels)
    try:
        q, qd, emg = smoothed_signals(rec, smoothing)
        t_impact, t_cut = _impact_times(rec, smoothing, impact, target, q, qd)
    except ValueError as err:
        raise ValueError(f"{rec.source}: {err}") from None
    t = rec.time
    if cut_at_impact:
        head = _until(rec, t_cut)
        keep = head.time.size
        try:
            q, qd, emg = smoothed_signals(head, smoothing)
        except ValueError as err:
            raise ValueError(f"{rec.source}: time: too few samples before the impact at "
                             f"{t_cut:.4g} s ({err})") from None
        gap = t_cut - t[keep - 1]
        if gap > 0:
            # second order: holding qdot loses qddot * gap (1.2 rad/s at 600 rad/s^2, 2 ms)
            qdd = np.gradient(qd[-3:], 1.0 / rec.sample_rate, edge_order=2)[-1]
            t = np.append(t[:keep], t_cut)
            q = np.append(q, q[-1] + qd[-1] * gap + 0.5 * qdd * gap ** 2)
            qd = np.append(qd, qd[-1] + qdd * gap)
            emg = np.vstack([emg, emg[-1:]])
        else:
            t = t[:keep]
    try:
        x, u = resample_window(t, q, qd, emg, t_impact - T, dt, steps, rec.source)
    except ValueError as err:
        raise ValueError(f"{err} (impact detected at {t_impact:.4g} s)") from None
    return x, u, t_impact


def _steps(dt: float, T: float) -> int:
    if not (dt > 0 and T > 0):
        raise ValueError(f"dt, T: must be positive, got dt={dt}, T={T}")
    steps = round(T / dt)
    if steps < 1 or abs(steps * dt - T) > 1e-9 * max(T, 1.0):
        raise ValueError(f"T: {T} s is not a whole number of control periods dt={dt} s")
    return steps


def sorted_labels(labels: Sequence[str]) -> list[str]:
    """One label per start position (see :func:`label_key`), spelled as first seen (stripped).

    Ordered numerically descending when all are numbers, else alphabetically.
    """
    first = {}
    for label in labels:
        first.setdefault(label_key(label), str(label).strip())
    if all(isinstance(key, float) for key in first):
        return [first[key] for key in sorted(first, reverse=True)]
    return sorted(first.values())


def average_trials(x_trials: ArrayLike, u_trials: ArrayLike,
                   labels: Sequence[str]) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Mean trajectory per start position: ``x`` (K, N+1, nx), ``u`` (K, N, nu), labels.

    Trials are grouped by :func:`label_key`; the labels are those of :func:`sorted_labels`.
    """
    x_trials, u_trials = np.asarray(x_trials, float), np.asarray(u_trials, float)
    if not (len(labels) == len(x_trials) == len(u_trials)):
        raise ValueError(f"labels: {len(labels)} labels for {len(x_trials)} state and "
                         f"{len(u_trials)} control trials")
    order = sorted_labels(labels)
    keys = [label_key(label) for label in labels]
    groups = [np.array([k == label_key(lab) for k in keys]) for lab in order]
    x = np.stack([x_trials[g].mean(axis=0) for g in groups])
    u = np.stack([u_trials[g].mean(axis=0) for g in groups])
    return x, u, order


def demonstrations_from_recordings(recordings: Sequence[Recording], channels: Sequence[str],
                                   dt: float, T: float, target: float | None = None, *,
                                   smoothing: Smoothing = Smoothing(), impact: str = "deceleration",
                                   cut_at_impact: bool = True, return_labels: bool = False
                                   ) -> Demonstrations | tuple[Demonstrations, list[str]]:
    """The ``K`` mean demonstrations ``eD`` from raw demonstration trials.

    Parameters
    ----------
    recordings : sequence of Recording
        Demonstration trials (babbling trials are an error); grouped by ``start_label``,
        labels equal as numbers being one start (see :func:`label_key`).
    channels : sequence of str
        EMG channels forming ``u``, in this order.
    dt : float
        Control period [s].
    T : float
        Task duration [s]; the impact is aligned to ``T``.
    target : float, optional
        Target angle [rad], needed by ``impact="crossing"``.
    smoothing : Smoothing
    impact : {"crossing", "peak_velocity", "deceleration"}
    cut_at_impact : bool
        Smooth each trial only up to its impact (see :func:`preprocess_trial`).
    return_labels : bool
        Also return the start labels in the order of ``Demonstrations.x``.

    Returns
    -------
    Demonstrations, or (Demonstrations, labels)
        Labels are ordered by :func:`sorted_labels`, each spelled as its first trial's.
    """
    if not recordings:
        raise ValueError("recordings: no demonstration trials given")
    if not channels:
        raise ValueError("channels: choose at least one EMG channel for u")
    xs, us, labels = [], [], []
    for rec in recordings:
        if rec.kind != "demonstration":
            raise ValueError(f"{rec.source}: kind: expected a demonstration, got {rec.kind!r}")
        x, u, _ = preprocess_trial(rec, channels, dt, T, target, smoothing, impact, cut_at_impact)
        xs.append(x)
        us.append(u)
        labels.append(rec.start_label)
    x, u, order = average_trials(xs, us, labels)
    demos = Demonstrations(x, u, dt)
    return (demos, order) if return_labels else demos
