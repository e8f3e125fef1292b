"""The paper's preprocessing of recorded demonstrations (Section IV-B).

(i) zero-phase Butterworth smoothing of angle and EMG, velocity from the smoothed
angle, (ii) detection of the impact time and temporal alignment of every trial so
that its impact falls at the task duration ``T``, then trimming to ``[0, T]`` and
resampling to the control period ``dt``, and finally averaging of the trials of each
start position into the ``K`` mean demonstrations ``eD`` with ``x = (q, qdot)`` and
``u`` the chosen EMG channels.

Resampling: alignment puts the control grid at sub-sample offsets, so states are
interpolated at the grid points and each control is the exact mean of the (linearly
interpolated) EMG over its control interval, matching a zero-order-hold control.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.integrate import cumulative_trapezoid
from scipy.signal import butter, savgol_filter, sosfiltfilt

from .demonstrations import Demonstrations
from .recordings import Recording

__all__ = [
    "Smoothing",
    "average_trials",
    "demonstrations_from_recordings",
    "detect_impact",
    "interval_means",
    "preprocess_trial",
    "resample_window",
    "smooth",
    "smoothed_signals",
    "sorted_labels",
    "velocity",
    "window_means",
]


@dataclass(frozen=True)
class Smoothing:
    """Butterworth low-pass settings; cut-offs in Hz, ``order`` of the single pass.

    ``sosfiltfilt`` runs the filter forward and backward, so the effective order is
    doubled and the phase is zero.  ``velocity`` is ``"gradient"`` (central
    differences of the smoothed angle) or ``"savgol"`` (Savitzky-Golay derivative,
    window ``savgol_window`` samples, cubic).  ``edge`` is the padding of
    :func:`smooth`.  The 50 Hz defaults suit a 500 Hz angle
    sensor and EMG envelopes feeding a 25-50 Hz controller: on the simulated experiment
    they recover the expert's plan to about 0.3 deg and 0.5 rad/s at impact (see
    ``benchmarks/results/recordings.md``); raw EMG must be rectified first.
    """

    angle_cutoff: float = 50.0
    emg_cutoff: float = 50.0
    order: int = 4
    velocity: str = "gradient"
    savgol_window: int = 11
    edge: str = "quadratic"


def smooth(signal, sample_rate: float, cutoff: float, order: int = 4,
           edge: str = "quadratic") -> np.ndarray:
    """Zero-phase Butterworth low-pass along axis 0 (``butter(output='sos')`` + ``sosfiltfilt``).

    Each end is padded over six periods of the cut-off, long enough for the filter's
    start-up transient to die out (below 1e-8 of the signal's slope) before the data.
    ``edge="quadratic"`` pads with a quadratic fitted to the last cut-off period of
    samples, which keeps value, slope and curvature: the velocity at a trial cut at
    the impact is the quantity of interest.  ``edge="odd"`` pads with the point
    reflection (value and slope only).
    """
    x = np.asarray(signal, dtype=float)
    nyquist = 0.5 * float(sample_rate)
    if not (0 < cutoff < nyquist):
        raise ValueError(f"cutoff: must lie in (0, {nyquist:g}) Hz (Nyquist), got {cutoff}")
    if int(order) != order or order < 1:
        raise ValueError(f"order: must be a positive integer, got {order}")
    sos = butter(int(order), cutoff, btype="low", output="sos", fs=float(sample_rate))
    period = int(np.ceil(sample_rate / cutoff))
    padlen = max(3 * (2 * len(sos) + 1), 6 * period)
    needed = padlen if edge == "odd" else max(3 * (2 * len(sos) + 1), period)
    if x.shape[0] <= needed:
        raise ValueError(f"signal: {x.shape[0]} samples, the filter needs more than {needed}")
    flat = x.reshape(x.shape[0], -1)
    if edge == "odd":
        before = 2 * flat[:1] - flat[padlen:0:-1]
        after = 2 * flat[-1:] - flat[-2:-padlen - 2:-1]
    elif edge == "quadratic":
        m = max(3, period)
        k = np.arange(m)
        head = np.polynomial.polynomial.polyfit(k, flat[:m], 2)
        tail = np.polynomial.polynomial.polyfit(k, flat[-m:], 2)
        before = np.polynomial.polynomial.polyval(np.arange(-padlen, 0), head).T
        after = np.polynomial.polynomial.polyval(m + np.arange(padlen), tail).T
    else:
        raise ValueError(f"edge: must be 'odd' or 'quadratic', got {edge!r}")
    padded = np.vstack([before, flat, after])
    # Remove the line joining the padded ends: the filter then starts and ends at rest,
    # and a ramp (which a zero-phase low-pass passes unchanged) needs no start-up.
    line = np.linspace(padded[0], padded[-1], padded.shape[0])
    out = sosfiltfilt(sos, padded - line, axis=0, padtype=None) + line
    return out[padlen:-padlen].reshape(x.shape)


def velocity(angle, sample_rate: float, method: str = "gradient",
             savgol_window: int = 11) -> np.ndarray:
    """Angular velocity [rad/s] of an (already smoothed) angle sampled at ``sample_rate``."""
    angle = np.asarray(angle, dtype=float)
    h = 1.0 / float(sample_rate)
    if method == "gradient":
        # second-order at the ends too: a trial cut at the impact ends there, and a
        # one-sided first-order difference would be off by qddot h / 2 (0.27 against
        # 0.16 rad/s mean error in qdot(T) on simulated hits)
        return np.gradient(angle, h, edge_order=2)
    if method == "savgol":
        return savgol_filter(angle, int(savgol_window), 3, deriv=1, delta=h)
    raise ValueError(f"velocity: method must be 'gradient' or 'savgol', got {method!r}")


def detect_impact(time, angle, qdot, method: str = "deceleration",
                  target: float | None = None) -> float:
    """Impact time [s] of one trial, to sub-sample precision.

    ``"crossing"``: first upward crossing of ``target`` [rad] by the angle, linearly
    interpolated between samples.  ``"peak_velocity"``: maximum of ``qdot``.
    ``"deceleration"``: the strongest deceleration (minimum of ``d qdot / dt``), where
    the ball takes the paddle's momentum.  Extrema are refined by a parabola through
    the extreme sample and its neighbours.
    """
    time, angle, qdot = (np.asarray(a, dtype=float) for a in (time, angle, qdot))
    if method == "crossing":
        if target is None:
            raise ValueError("target: the 'crossing' impact method needs a target angle")
        above = angle >= target
        idx = np.flatnonzero(above[1:] & ~above[:-1])
        if idx.size == 0:
            raise ValueError(f"angle: never crosses the target {np.rad2deg(target):.4g} deg "
                             f"from below (range {np.rad2deg(angle.min()):.4g} to "
                             f"{np.rad2deg(angle.max()):.4g} deg)")
        i = int(idx[0])
        frac = (target - angle[i]) / (angle[i + 1] - angle[i])
        return float(time[i] + frac * (time[i + 1] - time[i]))
    if method == "peak_velocity":
        return _peak_time(time, qdot)
    if method == "deceleration":
        return _peak_time(time, -np.gradient(qdot, time))
    raise ValueError(f"impact: method must be 'crossing', 'peak_velocity' or 'deceleration', "
                     f"got {method!r}")


def _peak_time(time: np.ndarray, y: np.ndarray) -> float:
    i = int(np.argmax(y))
    if 0 < i < len(y) - 1:
        y0, y1, y2 = y[i - 1:i + 2]
        curvature = y0 - 2 * y1 + y2
        offset = 0.5 * (y0 - y2) / curvature if curvature < 0 else 0.0
        return float(time[i] + offset * (time[i + 1] - time[i]))
    return float(time[i])


def window_means(time, signal, starts, ends) -> np.ndarray:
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


def interval_means(time, signal, edges) -> np.ndarray:
    """Mean of the linearly interpolated ``signal`` (n, c) over each ``[edges[k], edges[k+1]]``."""
    edges = np.asarray(edges, dtype=float)
    return window_means(time, signal, edges[:-1], edges[1:])


def resample_window(time, angle, qdot, emg, start: float, dt: float,
                    steps: int, source: str = "<memory>") -> tuple[np.ndarray, np.ndarray]:
    """States (steps+1, 2) at ``start + k dt`` and interval-mean controls (steps, c)."""
    grid = start + dt * np.arange(steps + 1)
    if grid[0] < time[0] - 1e-9 or grid[-1] > time[-1] + 1e-9:
        raise ValueError(f"{source}: time: the window {grid[0]:.4g}..{grid[-1]:.4g} s does not "
                         f"fit in the trial ({time[0]:.4g}..{time[-1]:.4g} s); the trial is "
                         f"too short for the horizon")
    x = np.column_stack([np.interp(grid, time, angle), np.interp(grid, time, qdot)])
    return x, interval_means(time, emg, grid)


def smoothed_signals(rec: Recording, smoothing: Smoothing) -> tuple[np.ndarray, ...]:
    """Smoothed angle, its velocity and smoothed EMG of one trial: ``(q, qdot, emg)``."""
    q = smooth(rec.angle, rec.sample_rate, smoothing.angle_cutoff, smoothing.order,
               smoothing.edge)
    qd = velocity(q, rec.sample_rate, smoothing.velocity, smoothing.savgol_window)
    emg = (smooth(rec.emg, rec.sample_rate, smoothing.emg_cutoff, smoothing.order, smoothing.edge)
           if rec.emg.shape[1] else rec.emg)
    return q, qd, emg


def preprocess_trial(recording: Recording, channels: Sequence[str], dt: float, T: float,
                     target: float | None = None, smoothing: Smoothing = Smoothing(),
                     impact: str = "deceleration",
                     cut_at_impact: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """One demonstration trial -> ``(x (N+1, 2), u (N, c), impact_time)``.

    The impact (see :func:`detect_impact`; ``target`` is the crossing angle) is placed
    at ``T``: the window is ``[t_impact - T, t_impact]`` with ``N = round(T / dt)``
    steps.  ``T`` must be a whole number of control periods.

    With ``cut_at_impact`` the raw trial is cut at the impact and smoothed again
    before resampling: the ball's impact is a step in velocity, and a zero-phase filter
    across it would report the mean of the velocities before and after as ``qdot(T)``.
    The state at ``t_impact`` (at most one sample past the cut) is extrapolated
    linearly from the last sample.
    """
    steps = _steps(dt, T)
    rec = recording.select(channels)
    try:
        q, qd, emg = smoothed_signals(rec, smoothing)
        t_impact = detect_impact(rec.time, q, qd, impact, target)
    except ValueError as err:
        raise ValueError(f"{rec.source}: {err}") from None
    t = rec.time
    if cut_at_impact:
        keep = int(np.searchsorted(t, t_impact + 1e-9 / rec.sample_rate, side="right"))
        head = Recording(t[:keep], rec.angle[:keep], rec.emg[:keep], rec.channels,
                         rec.sample_rate, rec.kind, rec.start_label, rec.source, rec.metadata)
        try:
            q, qd, emg = smoothed_signals(head, smoothing)
        except ValueError as err:
            raise ValueError(f"{rec.source}: time: too few samples before the impact at "
                             f"{t_impact:.4g} s ({err})") from None
        gap = t_impact - t[keep - 1]
        if gap > 0:
            t = np.append(t[:keep], t_impact)
            q = np.append(q, q[-1] + qd[-1] * gap)
            qd = np.append(qd, qd[-1])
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
    """Distinct labels, numerically descending when all are numbers, else alphabetical."""
    distinct = list(dict.fromkeys(labels))
    try:
        return sorted(distinct, key=lambda s: -float(s))
    except ValueError:
        return sorted(distinct)


def average_trials(x_trials, u_trials, labels: Sequence[str]) -> tuple[np.ndarray, np.ndarray,
                                                                      list[str]]:
    """Mean trajectory per label: ``x`` (K, N+1, nx), ``u`` (K, N, nu), label order."""
    x_trials, u_trials = np.asarray(x_trials, float), np.asarray(u_trials, float)
    order = sorted_labels(labels)
    labels = np.asarray(labels)
    x = np.stack([x_trials[labels == lab].mean(axis=0) for lab in order])
    u = np.stack([u_trials[labels == lab].mean(axis=0) for lab in order])
    return x, u, order


def demonstrations_from_recordings(recordings: Sequence[Recording], channels: Sequence[str],
                                   dt: float, T: float, target: float | None = None, *,
                                   smoothing: Smoothing = Smoothing(), impact: str = "deceleration",
                                   cut_at_impact: bool = True, return_labels: bool = False):
    """The ``K`` mean demonstrations ``eD`` from raw demonstration trials.

    Parameters
    ----------
    recordings : sequence of Recording
        Demonstration trials (babbling trials are an error); grouped by ``start_label``.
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
        Labels are ordered by :func:`sorted_labels`.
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
