"""Babbling transitions, uniform subsampling and the TD-error cross-validation loop."""

import numpy as np
import pytest

from mfal.babbling import (
    scaled_points,
    split_train_test,
    subsample_uniform,
    subsample_with_validation,
    transitions_from_recordings,
)
from mfal.demonstrations import Transitions
from mfal.recordings import Recording

RATE = 500.0


def ramp_recording(n=400, slope=1.5, label=""):
    t = np.arange(n) / RATE
    emg = np.column_stack([0.2 + 2.0 * t, 1.0 - t])
    return Recording(t, 0.1 + slope * t, emg, ("a", "b"), RATE, "babbling", label)


def test_transitions_of_a_ramp_are_exact():
    dt = 0.02   # 10 samples
    tr = transitions_from_recordings([ramp_recording(), ramp_recording(200)], ["b", "a"], dt)
    assert tr.M == (400 - 10) + (200 - 10) and tr.dt == dt
    np.testing.assert_allclose(tr.x_next[:, 0] - tr.x[:, 0], 1.5 * dt, atol=1e-9)
    np.testing.assert_allclose(tr.x[:, 1], 1.5, atol=1e-6)
    # u is the interval mean: the value at the interval's midpoint for a linear signal.
    t_mid = (tr.x[:, 0] - 0.1) / 1.5 + dt / 2
    np.testing.assert_allclose(tr.u, np.column_stack([1.0 - t_mid, 0.2 + 2.0 * t_mid]),
                               atol=1e-6)
    strided = transitions_from_recordings([ramp_recording()], ["a"], dt, stride=5)
    assert strided.M == 78 and strided.nu == 1   # 390 starts, every 5th


def test_transitions_reject_bad_input():
    demo = Recording(np.arange(100) / RATE, np.zeros(100), np.zeros((100, 1)), ("a",), RATE,
                     "demonstration", "0")
    with pytest.raises(ValueError, match="kind: expected babbling"):
        transitions_from_recordings([demo], ["a"], 0.02)
    with pytest.raises(ValueError, match="channels: missing"):
        transitions_from_recordings([ramp_recording()], ["c"], 0.02)
    with pytest.raises(ValueError, match="^stride: must be a positive integer, got 0"):
        transitions_from_recordings([ramp_recording()], ["a"], 0.02, stride=0)


def clustered(M=6000, seed=0):
    """A 3-D state-action cloud: 90% of points in a corner, the rest spread out."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(0, 1, (M, 3))
    dense = rng.random(M) < 0.9
    z[dense] *= 0.15
    return Transitions(z[:, :2], z[:, 2:], z[:, :2] + 0.01, 0.02)


def cell_counts(tr, idx, bins=5):
    z = scaled_points(tr)[idx]
    cells = np.minimum((z * bins).astype(int), bins - 1)
    _, counts = np.unique(cells, axis=0, return_counts=True)
    return counts


@pytest.mark.parametrize("method", ["grid", "kdtree"])
def test_subsample_covers_space_more_uniformly_than_random(method):
    tr = clustered()
    rng = np.random.default_rng(1)
    idx = subsample_uniform(tr, 300, rng, method=method)
    rand = rng.choice(tr.M, 300, replace=False)
    assert len(np.unique(idx)) == 300
    ours, theirs = cell_counts(tr, idx), cell_counts(tr, rand)
    # Random choice puts ~90% of its points into the one dense cell.
    assert theirs.max() > 0.8 * 300
    assert ours.max() < 0.25 * 300
    assert ours.size >= theirs.size
    assert ours.std() < 0.3 * theirs.std()


def test_kdtree_thinning_spreads_points_apart():
    tr = clustered()
    rng = np.random.default_rng(2)
    z = scaled_points(tr)
    from scipy.spatial.distance import pdist
    ours = pdist(z[subsample_uniform(tr, 200, rng, method="kdtree")]).min()
    theirs = pdist(z[rng.choice(tr.M, 200, replace=False)]).min()
    assert ours > 10 * theirs


def test_subsample_is_seeded_and_validated():
    tr = clustered(2000)
    a = subsample_uniform(tr, 100, np.random.default_rng(5))
    b = subsample_uniform(tr, 100, np.random.default_rng(5))
    c = subsample_uniform(tr, 100, np.random.default_rng(6))
    np.testing.assert_array_equal(a, b)
    assert set(a) != set(c)
    with pytest.raises(ValueError, match=r"n: must be an integer in \[1, 2000\]"):
        subsample_uniform(tr, 2001, np.random.default_rng(0))
    with pytest.raises(ValueError, match="^method: must be 'grid' or 'kdtree', got 'random'"):
        subsample_uniform(tr, 10, np.random.default_rng(0), method="random")


def test_split_train_test_is_disjoint():
    tr = clustered(2000)
    train, test = split_train_test(tr, 90, 20, np.random.default_rng(0))
    assert (train.M, test.M) == (90, 20)
    rows = {tuple(r) for r in np.hstack([train.x, train.u])}
    assert not rows & {tuple(r) for r in np.hstack([test.x, test.u])}


def linear_model_score(train: Transitions, test: Transitions) -> float:
    """Fit x_next ~ [x, u, 1] by least squares on train; mean squared error on test."""
    def design(t):
        return np.hstack([t.x, t.u, np.ones((t.M, 1))])
    coef, *_ = np.linalg.lstsq(design(train), train.x_next, rcond=None)
    return float(np.mean((design(test) @ coef - test.x_next) ** 2))


def noisy_linear_transitions(M=3000, seed=0):
    rng = np.random.default_rng(seed)
    x, u = rng.normal(size=(M, 2)), rng.uniform(0, 1, (M, 1))
    A = np.array([[1.0, 0.02], [-0.1, 0.95]])
    x_next = x @ A.T + 0.3 * u + 0.05 * rng.normal(size=(M, 2))
    return Transitions(x, u, x_next, 0.02)


def test_validation_accepts_a_good_fit_first_time():
    tr = noisy_linear_transitions()
    res = subsample_with_validation(tr, 90, 20, linear_model_score, threshold=0.01,
                                    max_retries=3, rng=np.random.default_rng(0))
    # Noise variance 0.0025 per output: the held-out error sits near it.
    assert res.accepted and res.retries == 0 and len(res.scores) == 1
    assert 0.001 < res.score < 0.005
    assert (res.train.M, res.test.M) == (90, 20)


def test_validation_counts_retries_and_reports_failure():
    tr = noisy_linear_transitions()
    scripted = iter([5.0, float("nan"), 0.7, 0.2, 9.0])
    res = subsample_with_validation(tr, 50, 10, lambda a, b: next(scripted), threshold=0.5,
                                    max_retries=4, rng=np.random.default_rng(0))
    assert res.accepted and res.retries == 3 and res.score == 0.2
    assert res.scores[:3] == [5.0, pytest.approx(np.nan, nan_ok=True), 0.7]
    assert "after 3 retries" in res.message
    never = subsample_with_validation(tr, 50, 10, lambda a, b: 1.0 + a.x[0, 0] ** 2,
                                      threshold=0.5, max_retries=2,
                                      rng=np.random.default_rng(0))
    assert not never.accepted and never.retries == 2 and len(never.scores) == 3
    assert never.score == min(never.scores)
    assert never.score == pytest.approx(1.0 + never.train.x[0, 0] ** 2)
    assert "no subsample reached" in never.message
    with pytest.raises(ValueError, match="max_retries"):
        subsample_with_validation(tr, 50, 10, linear_model_score, 0.1, -1,
                                  np.random.default_rng(0))
