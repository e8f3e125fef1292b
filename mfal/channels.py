"""Whitening of recorded control channels, so that the learner does not depend on sensor placement.

Table II of the paper (Section IV-B) asks whether "casually placed" EMG channels
teach the same cost: ``(u1, u2)``, ``(u1, u3)``, ``(u2, u3)`` and all three see the
same two muscles through different gains and mixings.  A basis over the raw
channels (and its ridge) sees a different function in each of these coordinate
systems.  Whitening the recorded channels removes that:

- the principal components of the channels' covariance that carry at least
  ``min_variance_ratio`` of the largest one's variance are kept (the rest is
  sensor noise: three channels of two muscles span two dimensions), each scaled
  to unit variance;
- two invertible mixings of the same activations then differ by a rotation of the
  whitened coordinates, to which :class:`mfal.product_basis.QuadraticInControls`
  with ``control_map`` is invariant (ridge included).  The whole oracle is then
  invariant when its greedy step searches recorded actions picked independently of
  the channels (``action_candidates`` in the ``"state-change"`` space) and the cost
  features do not read ``u`` (the hitting basis penalises acceleration); a box of
  raw channel ranges, or a cost on the channels themselves, is not invariant.

Only the recorded actions are used: no model, no knowledge of the muscles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .demonstrations import check_array

__all__ = ["ControlWhitening", "control_whitening"]


@dataclass(frozen=True, eq=False)
class ControlWhitening:
    """``s = A (u - center)``: the kept principal components at unit variance.

    Attributes
    ----------
    A : array (k, nu)
        Rows: principal directions divided by their standard deviation.
    center : array (nu,)
        Mean of the recorded controls.
    variances : array (nu,)
        Every component's variance, largest first.
    kept : int
        ``k``, components at or above ``min_variance_ratio`` of the largest.
    """

    A: np.ndarray
    center: np.ndarray
    variances: np.ndarray
    kept: int

    @property
    def control_map(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, center)`` for :class:`~mfal.product_basis.QuadraticInControls`."""
        return self.A, self.center

    def __call__(self, u: ArrayLike) -> np.ndarray:
        """Whitened coordinates ``(P, k)`` of controls ``u`` (P, nu)."""
        u = check_array("u", u, 2)
        if u.shape[1] != self.center.size:
            raise ValueError(f"u: expected {self.center.size} columns, got {u.shape[1]}")
        return (u - self.center) @ self.A.T


def control_whitening(u: ArrayLike, *, min_variance_ratio: float = 1e-3) -> ControlWhitening:
    """Fit the whitening of recorded controls ``u`` (M, nu).

    Parameters
    ----------
    u : array (M, nu)
        Recorded controls (e.g. EMG channels) of the training transitions.
    min_variance_ratio : float
        Keep the principal components whose variance is at least this fraction of
        the largest one's.  On the sensor study's simulated channels (two muscles,
        three sensors) the second muscle direction holds 0.05-0.17 of the first's
        variance and sensor noise 1e-4, so 1e-3 separates them by a factor of 8
        and more.

    Returns
    -------
    ControlWhitening
    """
    u = check_array("u", u, 2)
    if u.shape[0] < 2:
        raise ValueError(f"u: need at least 2 recorded controls to whiten, got {u.shape[0]}")
    if not (np.isfinite(min_variance_ratio) and 0 < min_variance_ratio <= 1):
        raise ValueError(f"min_variance_ratio: must be in (0, 1], got {min_variance_ratio}")
    center = u.mean(axis=0)
    variances, vectors = np.linalg.eigh(np.atleast_2d(np.cov(u, rowvar=False)))
    variances, vectors = variances[::-1], vectors[:, ::-1]   # largest first
    if not variances[0] > 0:
        raise ValueError("u: the recorded controls do not vary (zero covariance)")
    kept = int(np.count_nonzero(variances >= min_variance_ratio * variances[0]))
    # each direction's sign fixed (largest entry positive): the same data, the same map
    signs = np.sign(vectors[np.argmax(np.abs(vectors), axis=0), np.arange(vectors.shape[1])])
    vectors = vectors * signs
    A = (vectors[:, :kept] / np.sqrt(variances[:kept])).T
    return ControlWhitening(A, center, np.maximum(variances, 0.0), kept)
