"""Impact time of a hitting trial, for the temporal alignment of Section IV-B.

The paper aligns its recorded hits "around the time of impact ``T``".  The ball's
impact is a step in the paddle's velocity (the ball takes part of its momentum) and a
kink in the angle.  :func:`detect_impact` finds candidate times on already smoothed
signals; :func:`contact_time` refines the velocity step on the raw angle by a
least-squares change-point fit (``scipy.optimize.minimize_scalar``), because a
low-pass across the step moves the strongest deceleration (see its docstring).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import minimize_scalar

__all__ = ["contact_time", "detect_impact", "peak_time"]

# Degree of the polynomial on each side of the contact in the change-point fit: cubic
# pieces absorb a constant jerk, which quadratics over 2 x 20 samples do not (on the
# simulated hits a quadratic fit is 0.05 ms early at 10 samples a side, 0.38 ms at 20).
_DEGREE = 3


def detect_impact(time: ArrayLike, angle: ArrayLike, qdot: ArrayLike, method: str = "deceleration",
                  target: float | None = None) -> float:
    """Impact time [s] on smoothed signals, to sub-sample precision.

    ``"crossing"``: first upward crossing of ``target`` [rad] by ``angle``, linearly
    interpolated between samples.  ``"peak_velocity"``: the maximum of ``qdot``.
    ``"deceleration"``: the strongest deceleration (minimum of ``d qdot / dt``).  Extrema
    are refined by a parabola through the extreme sample and its neighbours.

    On a trial smoothed across the ball's impact these are estimates with known biases,
    which :func:`mfal.preprocessing.impact_time` removes.  The strongest deceleration of
    a smoothed velocity step lies about ``(a_before - a_after) s^2 / dv`` after the step
    (``a``: the accelerations either side, ``dv``: the velocity drop, ``s^2 = -g(0) /
    g''(0)`` for the smoothed response ``g`` to a unit step; ``s`` is about 5.3 ms at
    50 Hz, order 4): 1.5 ms late for a paddle accelerating at 600 rad/s^2 into a 14.4
    rad/s drop and braking at 200 rad/s^2 after it, 0.06-0.10 ms on the simulated hits.
    The maximum of a smoothed velocity can be the filter's overshoot just before the
    drop (11.5 ms before the contact on simulated hits that peak 23-25 ms before it).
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
        return peak_time(time, qdot)
    if method == "deceleration":
        return peak_time(time, -np.gradient(qdot, time))
    raise ValueError(f"impact: method must be 'crossing', 'peak_velocity' or 'deceleration', "
                     f"got {method!r}")


def peak_time(time: ArrayLike, y: ArrayLike) -> float:
    """Time of the maximum of ``y``, refined by a parabola through its neighbours.

    A maximum at the first or last sample is returned as that sample's time.
    """
    time, y = np.asarray(time, dtype=float), np.asarray(y, dtype=float)
    i = int(np.argmax(y))
    if 0 < i < len(y) - 1:
        y0, y1, y2 = y[i - 1:i + 2]
        curvature = y0 - 2 * y1 + y2
        offset = 0.5 * (y0 - y2) / curvature if curvature < 0 else 0.0
        return float(time[i] + offset * (time[i + 1] - time[i]))
    return float(time[i])


def _kink_residual(s: np.ndarray, q: np.ndarray) -> float:
    """Squared residual of ``q`` against two cubics in ``s`` (scaled to about [-1, 1])
    that meet at ``s = 0``; normal equations, well conditioned at this scale."""
    before, after = np.minimum(s, 0.0), np.maximum(s, 0.0)
    design = np.column_stack([np.ones_like(s)] + [before ** p for p in range(1, _DEGREE + 1)]
                             + [after ** p for p in range(1, _DEGREE + 1)])
    r = q - design @ np.linalg.solve(design.T @ design, design.T @ q)
    return float(r @ r)


def contact_time(time: ArrayLike, angle: ArrayLike, guess: float, half_width: int,
                 search: int = 3) -> float:
    """Time [s] of the velocity step in the raw ``angle`` near ``guess``.

    The angle over ``half_width`` samples either side of ``guess`` (fewer where the
    trial ends) is fitted by two cubics that share their value at the contact time
    ``t_c`` (the angle is continuous; its velocity, acceleration and jerk may jump).
    ``t_c`` minimises the squared residual over the ``search`` samples either side of
    ``guess``: first at the samples, then by a bounded scalar minimisation in each
    interval next to the two best samples (the residual has a kink at every sample).
    Times are taken relative to the sample nearest ``guess``, so that an absolute clock
    (1.7e9 s) does not cost the minimiser its precision.  The fit is exact for
    piecewise-cubic motion: unlike the strongest deceleration of a smoothed velocity it
    does not depend on the accelerations either side.  It is noisier, as it averages
    over its window only: on 20 simulated hits with 0.1 deg angle noise its error is
    +0.01 +- 0.14 ms, against +0.05 +- 0.11 ms for the strongest deceleration at 50 Hz
    (without noise +0.024 ms against +0.081 ms).

    Raises
    ------
    ValueError
        When fewer than ``search + 4`` samples lie on either side of ``guess``.
    """
    time, angle = np.asarray(time, dtype=float), np.asarray(angle, dtype=float)
    if int(search) != search or search < 1:
        raise ValueError(f"search: must be a positive integer, got {search}")
    least = search + _DEGREE + 1  # samples a side: every searched split leaves a cubic's 4
    if int(half_width) != half_width or half_width < least:
        raise ValueError(f"half_width: must be an integer >= search + {_DEGREE + 1} = "
                         f"{least}, got {half_width}")
    i = int(np.argmin(np.abs(time - guess)))
    if i < least or time.size - 1 - i < least:
        raise ValueError(f"time: the contact fit needs {least} samples either side of the "
                         f"impact at {guess:.4g} s; the trial has {i} before and "
                         f"{time.size - 1 - i} after")
    window = slice(max(i - half_width, 0), i + half_width + 1)  # clipped to the trial
    t, q = time[window] - time[i], angle[window]
    h = time[i + 1] - time[i]
    scale, offset = half_width * h, q.mean()

    def residual(tc):
        return _kink_residual((t - tc) / scale, q - offset)

    ks = np.arange(i - search, i + search + 1)
    at_samples = np.array([residual(time[k] - time[i]) for k in ks])
    intervals = {k + d for k in ks[np.argsort(at_samples)[:2]] for d in (-1, 0)}
    best_time, best_residual = time[ks[np.argmin(at_samples)]] - time[i], at_samples.min()
    for k in sorted(intervals & set(range(i - search, i + search))):
        found = minimize_scalar(residual, bounds=(time[k] - time[i], time[k + 1] - time[i]),
                                method="bounded", options={"xatol": 1e-6 * h})
        if found.fun < best_residual:
            best_time, best_residual = float(found.x), float(found.fun)
    return float(time[i] + best_time)
