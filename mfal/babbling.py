"""Auxiliary data ``aD`` from babbling recordings (Section IV-B).

Transitions ``(x, u, x_next)`` at the control period are cut from random "babbling"
movements, one per sample (a sliding window), then subsampled to a roughly uniform
coverage of the scaled state-action space: the paper takes 900 training and 200 test
points out of 15,000 and, when the value fit's TD error (relative RMS) on the test
points is large, subsamples again and retries (:func:`subsample_with_validation`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from .demonstrations import Transitions
from .preprocessing import Smoothing, smoothed_signals, window_means
from .recordings import Recording

__all__ = [
    "SPACES",
    "SubsampleResult",
    "action_candidates",
    "scaled_points",
    "split_train_test",
    "subsample_uniform",
    "subsample_with_validation",
    "transitions_from_recordings",
]


def transitions_from_recordings(recordings: Sequence[Recording], channels: Sequence[str],
                                dt: float, *, smoothing: Smoothing | None = None,
                                stride: int = 1) -> Transitions:
    """Every transition ``(x(t), mean u over [t, t+dt], x(t+dt))`` of the babbling trials.

    Parameters
    ----------
    recordings : sequence of Recording
        Babbling trials; transitions never cross from one trial into the next.
    channels : sequence of str
        EMG channels forming ``u``.
    dt : float
        Control period [s]; need not be a whole number of samples.
    smoothing : Smoothing, optional
        Use the same filters as for the demonstrations, so both data sets agree
        (default ``Smoothing()``, as there).
    stride : int
        Samples between successive transition starts (1: one per sample).
    """
    if not recordings:
        raise ValueError("recordings: no babbling trials given")
    if not channels:
        raise ValueError("channels: choose at least one EMG channel for u")
    if int(stride) != stride or stride < 1:
        raise ValueError(f"stride: must be a positive integer, got {stride}")
    if not dt > 0:
        raise ValueError(f"dt: must be positive, got {dt}")
    smoothing = Smoothing() if smoothing is None else smoothing
    xs, us, xns = [], [], []
    for rec in recordings:
        if rec.kind != "babbling":
            raise ValueError(f"{rec.source}: kind: expected babbling, got {rec.kind!r}")
        rec = rec.select(channels)
        if rec.duration < dt:
            raise ValueError(f"{rec.source}: time: trial lasts {rec.duration:.4g} s, shorter "
                             f"than one control period {dt} s")
        try:
            q, qd, emg = smoothed_signals(rec, smoothing)
        except ValueError as err:
            raise ValueError(f"{rec.source}: {err}") from None
        t = rec.time
        starts = t[t + dt <= t[-1] + 1e-9][::int(stride)]
        ends = starts + dt
        xs.append(np.column_stack([np.interp(starts, t, q), np.interp(starts, t, qd)]))
        xns.append(np.column_stack([np.interp(ends, t, q), np.interp(ends, t, qd)]))
        us.append(window_means(t, emg, starts, ends))
    return Transitions(np.vstack(xs), np.vstack(us), np.vstack(xns), dt)


SPACES = ("state-action", "state-change")
METHODS = ("grid", "kdtree")  # subsample_uniform's methods


def scaled_points(transitions: Transitions, bounds: tuple[ArrayLike, ArrayLike] | None = None,
                  space: str = "state-action") -> np.ndarray:
    """Points of the transitions scaled to ``[0, 1]`` per dimension.

    ``space="state-action"``: ``(x, u)``.  ``"state-change"``: ``(x, (x_next - x) / dt)``,
    the state and what the action did to it, which does not depend on the channels
    that form ``u``: every channel combination of one recording then gets the same
    subsample (the sensor study's comparison).
    ``bounds`` is ``(low, high)`` of the points' length; default: the data's range.
    """
    if space == "state-action":
        z = np.hstack([transitions.x, transitions.u])
    elif space == "state-change":
        z = np.hstack([transitions.x, (transitions.x_next - transitions.x) / transitions.dt])
    else:
        raise ValueError(f"space: must be one of {', '.join(SPACES)}, got {space!r}")
    lo, hi = (z.min(axis=0), z.max(axis=0)) if bounds is None else map(np.asarray, bounds)
    if lo.shape != (z.shape[1],) or hi.shape != (z.shape[1],):
        raise ValueError(f"bounds: expected two arrays of length {z.shape[1]}")
    span = np.where(hi > lo, hi - lo, 1.0)
    return (z - lo) / span


def _grid_cells(z: np.ndarray, bins: int) -> np.ndarray:
    cells = np.minimum((z * bins).astype(np.int64), bins - 1)
    _, cell_id = np.unique(cells, axis=0, return_inverse=True)
    return cell_id.ravel()


def _grid_subsample(z: np.ndarray, n: int, rng: np.random.Generator,
                    bins: int | None) -> np.ndarray:
    if bins is None:
        # Coarsest grid with at least n occupied cells: one point per cell where possible.
        bins = next((b for b in range(2, 65) if np.unique(_grid_cells(z, b)).size >= n), 64)
    cell_id = _grid_cells(z, bins)
    # Round robin over cells in random order: rank each point within its (shuffled) cell.
    perm = rng.permutation(z.shape[0])
    order = perm[np.argsort(cell_id[perm], kind="stable")]
    sorted_cells = cell_id[order]
    first = np.searchsorted(sorted_cells, sorted_cells, side="left")
    rank = np.arange(order.size) - first
    cell_priority = rng.permutation(cell_id.max() + 1)[sorted_cells]
    pick = np.lexsort((cell_priority, rank))[:n]
    return order[pick]


def _thinning(z: np.ndarray, radius: float, perm: np.ndarray, tree: cKDTree) -> list[int]:
    removed = np.zeros(z.shape[0], dtype=bool)
    kept = []
    for i in perm:
        if not removed[i]:
            kept.append(int(i))
            removed[tree.query_ball_point(z[i], radius)] = True
    return kept


def _kdtree_subsample(z: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Greedy Poisson-disc thinning: the largest radius that still keeps ``n`` points."""
    tree = cKDTree(z)
    perm = rng.permutation(z.shape[0])
    lo, hi = 0.0, float(np.sqrt(z.shape[1]))
    best = perm[:n].tolist()
    for _ in range(20):
        radius = 0.5 * (lo + hi)
        kept = _thinning(z, radius, perm, tree)
        if len(kept) >= n:
            lo, best = radius, kept
        else:
            hi = radius
    return np.asarray(best[:n])


def subsample_uniform(transitions: Transitions, n: int, rng: np.random.Generator, *,
                      method: str = "grid", bins: int | None = None,
                      bounds: tuple[ArrayLike, ArrayLike] | None = None,
                      space: str = "state-action") -> np.ndarray:
    """Indices of ``n`` transitions covering a scaled space roughly uniformly.

    ``space``: the state-action space, or the state-change space of
    :func:`scaled_points`.

    ``"grid"``: stratified sampling over the cells of a regular grid (``bins`` per
    dimension, default the coarsest grid with ``n`` occupied cells), taking one random
    point from each cell in turn.  ``"kdtree"``: greedy thinning with a ``cKDTree``,
    keeping points at least a radius apart (the largest radius that keeps ``n``).
    """
    M = transitions.M
    if int(n) != n or not 1 <= n <= M:
        raise ValueError(f"n: must be an integer in [1, {M}] (the number of transitions), got {n}")
    z = scaled_points(transitions, bounds, space)
    if method == "grid":
        if bins is not None and (int(bins) != bins or bins < 1):
            raise ValueError(f"bins: must be a positive integer, got {bins}")
        return _grid_subsample(z, int(n), rng, bins)
    if method == "kdtree":
        return _kdtree_subsample(z, int(n), rng)
    raise ValueError(f"method: must be {' or '.join(map(repr, METHODS))}, got {method!r}")


ACTION_SPACES = ("action", "state-change")


def action_candidates(transitions: Transitions, n: int, rng: np.random.Generator, *,
                      space: str = "action") -> np.ndarray:
    """``n`` recorded actions (n, nu) covering the recorded action set roughly uniformly.

    As the greedy step's candidate set, they keep the policy on actions the data
    contains: a box of channel ranges also holds channel combinations that no
    muscle activity produces (with a mixed channel, most of the box), where a fitted
    value only extrapolates.  ``space="action"`` stratifies over a grid of the scaled
    actions; ``"state-change"`` takes the actions of the transitions that
    :func:`subsample_uniform` picks in the state-change space, the same transitions
    whichever channels form ``u`` (the sensor study's comparison).  ``rng`` is drawn
    from once.
    """
    u = transitions.u
    if int(n) != n or not 1 <= n <= len(u):
        raise ValueError(f"n: must be an integer in [1, {len(u)}] (the number of transitions), "
                         f"got {n}")
    local = np.random.default_rng(int(rng.integers(2**63)))
    if space == "state-change":
        return u[np.sort(subsample_uniform(transitions, int(n), local, space=space))]
    if space != "action":
        raise ValueError(f"space: must be one of {', '.join(ACTION_SPACES)}, got {space!r}")
    lo, hi = u.min(axis=0), u.max(axis=0)
    z = (u - lo) / np.where(hi > lo, hi - lo, 1.0)
    return u[np.sort(_grid_subsample(z, int(n), local, None))]


def split_train_test(transitions: Transitions, n_train: int, n_test: int,
                     rng: np.random.Generator, method: str = "grid",
                     space: str = "state-action") -> tuple[Transitions, Transitions]:
    """A uniform subsample of ``n_train + n_test`` transitions (in ``space``, see
    :func:`scaled_points`), split at random."""
    train, test = _split_indices(transitions, n_train, n_test, rng, method, space)
    return transitions.subset(train), transitions.subset(test)


def _split_indices(transitions, n_train, n_test, rng, method, space):
    for name, v in (("n_train", n_train), ("n_test", n_test)):
        if int(v) != v or v < 1:
            raise ValueError(f"{name}: must be a positive integer, got {v}")
    n_train, n_test = int(n_train), int(n_test)
    if n_train + n_test > transitions.M:
        raise ValueError(f"n_train, n_test: {n_train} + {n_test} exceed the babbling's "
                         f"{transitions.M} transitions")
    idx = subsample_uniform(transitions, n_train + n_test, rng, method=method, space=space)
    idx = rng.permutation(idx)
    return idx[:n_train], idx[n_train:]


@dataclass
class SubsampleResult:
    """Outcome of :func:`subsample_with_validation`.

    ``retries`` counts resamples after the first attempt; ``scores`` holds every
    attempt's held-out error.  ``accepted`` is False when no attempt reached the
    threshold within ``max_retries``; ``train``/``test``/``score`` are then the best
    attempt's, and ``message`` says so.  ``train_index``/``test_index`` are their rows
    in the transitions given (to take the same subsample of other channels).
    """

    train: Transitions
    test: Transitions
    score: float
    retries: int
    accepted: bool
    scores: list = field(default_factory=list)
    message: str = ""
    train_index: np.ndarray | None = None
    test_index: np.ndarray | None = None


def subsample_with_validation(transitions: Transitions, n_train: int, n_test: int,
                              fit_and_score: Callable[[Transitions, Transitions], float],
                              threshold: float, max_retries: int,
                              rng: np.random.Generator, method: str = "grid",
                              space: str = "state-action") -> SubsampleResult:
    """Subsample train/test sets until the held-out error is at most ``threshold``.

    Parameters
    ----------
    fit_and_score : callable (train, test) -> float
        Fits the value function on ``train`` and returns its TD error (relative RMS) on
        ``test`` (supplied by the model-free learner).  A non-finite score counts as a
        failed attempt.
    threshold : float
    max_retries : int
        Resamples allowed after the first attempt.
    method, space : str
        How and in which space to subsample (:func:`subsample_uniform`).
    """
    if not np.isfinite(threshold):
        raise ValueError(f"threshold: must be finite, got {threshold}")
    if int(max_retries) != max_retries or max_retries < 0:
        raise ValueError(f"max_retries: must be a non-negative integer, got {max_retries}")
    best, scores = None, []
    for attempt in range(int(max_retries) + 1):
        rows = _split_indices(transitions, n_train, n_test, rng, method, space)
        train, test = transitions.subset(rows[0]), transitions.subset(rows[1])
        score = float(fit_and_score(train, test))
        scores.append(score)
        if np.isfinite(score) and (best is None or score < best[2]):
            best = (train, test, score, rows)
        if np.isfinite(score) and score <= threshold:
            return SubsampleResult(train, test, score, attempt, True, scores,
                                   f"held-out error {score:.4g} <= {threshold:.4g} after "
                                   f"{attempt} retr{'y' if attempt == 1 else 'ies'}", *rows)
    if best is not None:
        train, test, score, rows = best
    else:
        score = float("nan")
    return SubsampleResult(train, test, score, int(max_retries), False, scores,
                           f"no subsample reached held-out error <= {threshold:.4g} in "
                           f"{int(max_retries) + 1} attempts; returning the best "
                           f"({score:.4g})", *rows)
