"""Step (i) of the paper's preprocessing (Section IV-B): zero-phase smoothing.

Zero-phase Butterworth low-pass of the angle and the EMG (``scipy.signal.butter`` +
``sosfiltfilt``) and the velocity from the smoothed angle, with the settings of
:class:`Smoothing`.  :mod:`mfal.preprocessing` (alignment, resampling, averaging)
and :mod:`mfal.babbling` build on it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.signal import butter, savgol_filter, sosfiltfilt

from .recordings import Recording

__all__ = ["Smoothing", "smooth", "smoothed_signals", "velocity"]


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

    def __post_init__(self):
        for name in ("angle_cutoff", "emg_cutoff"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name}: must be a positive cut-off in Hz, got {value}")
        if int(self.order) != self.order or self.order < 1:
            raise ValueError(f"order: must be a positive integer, got {self.order}")
        if self.velocity not in ("gradient", "savgol"):
            raise ValueError(f"velocity: must be 'gradient' or 'savgol', got {self.velocity!r}")
        if int(w := self.savgol_window) != w or w < 5 or w % 2 == 0:
            raise ValueError(f"savgol_window: must be an odd integer >= 5 (a cubic fit), got {w}")
        if self.edge not in ("odd", "quadratic"):
            raise ValueError(f"edge: must be 'odd' or 'quadratic', got {self.edge!r}")


def smooth(signal: ArrayLike, sample_rate: float, cutoff: float, order: int = 4,
           edge: str = "quadratic", *, name: str | Sequence[str] = "signal") -> np.ndarray:
    """Zero-phase Butterworth low-pass along axis 0 (``butter(output='sos')`` + ``sosfiltfilt``).

    Each end is padded over six periods of the cut-off, long enough for the filter's
    start-up transient to die out (below 1e-8 of the signal's slope) before the data.
    ``edge="quadratic"`` pads with a quadratic fitted to the last cut-off period of
    samples, which keeps value, slope and curvature: the velocity at a trial cut at
    the impact is the quantity of interest.  ``edge="odd"`` pads with the point
    reflection (value and slope only), which needs six cut-off periods of samples.
    ``name`` is what error messages call the signal (e.g. ``"angle"``), or a sequence
    naming its columns (e.g. the EMG channels).
    """
    x = np.asarray(signal, dtype=float)
    columns = None if isinstance(name, str) else [str(c) for c in name]
    label = name if columns is None else f"channels {columns}"
    nyquist = 0.5 * float(sample_rate)
    if not (0 < cutoff < nyquist):
        raise ValueError(f"cutoff: must lie in (0, {nyquist:g}) Hz (Nyquist), got {cutoff}")
    if int(order) != order or order < 1:
        raise ValueError(f"order: must be a positive integer, got {order}")
    if edge not in ("odd", "quadratic"):
        raise ValueError(f"edge: must be 'odd' or 'quadratic', got {edge!r}")
    bad = ~np.isfinite(x)
    if bad.any():
        row, *col = np.argwhere(bad)[0]
        which = label if columns is None or not col else f"channel {columns[col[0]]!r}"
        raise ValueError(f"{which}: {int(bad.sum())} NaN or inf value(s), first at sample {row}; "
                         f"the filter would spread them over the whole signal")
    sos = butter(int(order), cutoff, btype="low", output="sos", fs=float(sample_rate))
    period = int(np.ceil(sample_rate / cutoff))
    padlen = max(3 * (2 * len(sos) + 1), 6 * period)
    needed = padlen if edge == "odd" else max(3 * (2 * len(sos) + 1), period)
    if x.shape[0] <= needed:
        need = "six cut-off periods" if edge == "odd" else "one cut-off period"
        raise ValueError(f"{label}: {x.shape[0]} samples, too short for the {cutoff:g} Hz "
                         f"low-pass with edge={edge!r}, which needs more than {needed} "
                         f"({need} at {float(sample_rate):g} Hz); use a longer trial or a "
                         f"higher cut-off")
    flat = x.reshape(x.shape[0], -1)
    if edge == "odd":
        before = 2 * flat[:1] - flat[padlen:0:-1]
        after = 2 * flat[-1:] - flat[-2:-padlen - 2:-1]
    else:
        m = max(3, period)
        k = np.arange(m)
        head = np.polynomial.polynomial.polyfit(k, flat[:m], 2)
        tail = np.polynomial.polynomial.polyfit(k, flat[-m:], 2)
        before = np.polynomial.polynomial.polyval(np.arange(-padlen, 0), head).T
        after = np.polynomial.polynomial.polyval(m + np.arange(padlen), tail).T
    padded = np.vstack([before, flat, after])
    # Remove the line joining the padded ends: the filter then starts and ends at rest,
    # and a ramp (which a zero-phase low-pass passes unchanged) needs no start-up.
    line = np.linspace(padded[0], padded[-1], padded.shape[0])
    out = sosfiltfilt(sos, padded - line, axis=0, padtype=None) + line
    return out[padlen:-padlen].reshape(x.shape)


def velocity(angle: ArrayLike, sample_rate: float, method: str = "gradient",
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


def smoothed_signals(rec: Recording, smoothing: Smoothing) -> tuple[np.ndarray, ...]:
    """Smoothed angle, velocity and EMG of one trial, ``(q, qdot, emg)``; errors name the
    :class:`Smoothing` field or the signal (``angle``, the EMG channels)."""
    nyquist = 0.5 * rec.sample_rate
    for field in ("angle_cutoff", "emg_cutoff"):
        if getattr(smoothing, field) >= nyquist:
            raise ValueError(f"smoothing.{field}: {getattr(smoothing, field):g} Hz must lie "
                             f"below the Nyquist frequency {nyquist:g} Hz of the trial")
    q = smooth(rec.angle, rec.sample_rate, smoothing.angle_cutoff, smoothing.order,
               smoothing.edge, name="angle")
    if smoothing.velocity == "savgol" and q.size < smoothing.savgol_window:
        raise ValueError(f"smoothing.savgol_window: {smoothing.savgol_window} samples, longer "
                         f"than the trial's {q.size}")
    qd = velocity(q, rec.sample_rate, smoothing.velocity, smoothing.savgol_window)
    emg = (smooth(rec.emg, rec.sample_rate, smoothing.emg_cutoff, smoothing.order, smoothing.edge,
                  name=rec.channels) if rec.emg.shape[1] else rec.emg)
    return q, qd, emg
