"""Auxiliary data ``aD`` for simulation studies (paper Section III-B, Algorithm 3 input).

The human's "random movements": state-action points spread over a box (independent
uniform draws or a scrambled Halton design) and stepped once through the
*demonstrator's* plant.  This simulates the human, so it
lives with the studies; the learner sees only the resulting :class:`Transitions`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.stats import qmc

from mfal.demonstrations import Transitions
from models.plant import Plant

__all__ = ["auxiliary_transitions", "step_transitions", "DESIGNS"]


def _box(name: str, box, n: int) -> tuple[np.ndarray, np.ndarray]:
    try:
        lo, hi = box
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a pair (lo, hi)") from None
    try:
        lo = np.broadcast_to(np.asarray(lo, float), (n,)).copy()
        hi = np.broadcast_to(np.asarray(hi, float), (n,)).copy()
    except ValueError:
        raise ValueError(f"{name}: lo and hi must have {n} entries, got {np.shape(lo)}, "
                         f"{np.shape(hi)}") from None
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi)):
        raise ValueError(f"{name}: need finite lo <= hi of length {n}, got lo={lo}, hi={hi}")
    return lo, hi


DESIGNS = ("uniform", "halton")


def auxiliary_transitions(plant: Plant, dt: float, samples: int, rng: np.random.Generator, *,
                          state_box: tuple[ArrayLike, ArrayLike],
                          control_box: tuple[ArrayLike, ArrayLike] | None = None,
                          method: str = "rk4", substeps: int = 1, design: str = "uniform",
                          keep_next_in_box: bool = False) -> Transitions:
    """``samples`` ``(x, u)`` spread over a box, each stepped once through ``plant``.

    Parameters
    ----------
    plant : Plant
        The demonstrator's (true) dynamics.
    dt : float
        Control period of one transition.
    samples : int
        ``M``.
    rng : numpy.random.Generator
        Seeded generator; the same seed gives the same data.
    state_box : (lo, hi)
        Per-state-dimension sampling box.
    control_box : (lo, hi), optional
        Default: the plant's control bounds (must then be finite).
    design : {"uniform", "halton"}
        ``"uniform"``: independent uniform draws.  ``"halton"``: a scrambled Halton
        sequence (:class:`scipy.stats.qmc.Halton`, seeded from ``rng``), which covers
        the box more evenly, as the paper's subsampling of babbling data to a roughly
        uniform coverage does.  The wrist and LQR studies use it: with the wrist study's
        basis (4 x 3 grid for the terms in ``u``) MF-MWAL's weight error falls from
        0.100 to 0.063 (50 trials; benchmarks/results/wrist_mf_structure.md, part F),
        on LQR from 0.031 to 0.023 at M = 300.  With the single 6 x 6 grid it did not
        help (value error at ``w*``, ``eps = 0.1``: 0.081 to 0.067, but no lower weight
        error; wrist_value_accuracy.md, wrist_mf_mwal.md).
    keep_next_in_box : bool
        Keep only transitions that end inside ``state_box`` (drawn in batches of
        ``4 samples`` until ``samples`` are kept), as babbling confined to the box would
        give.  The LQR study's graph Laplacian needs it: next states outside the data's
        support are where its Nystrom extension extrapolates, and about a quarter of
        unfiltered transitions end there (weight error 0.27-0.36 without the filter,
        0.005-0.018 with it, seeds 0-2 at M = 300).
    """
    if int(samples) != samples or samples < 1:
        raise ValueError(f"samples: must be a positive integer, got {samples}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    if not isinstance(keep_next_in_box, (bool, np.bool_)):
        raise ValueError(f"keep_next_in_box: expected True or False, got {keep_next_in_box!r}")
    if keep_next_in_box:
        return _kept_in_box(plant, dt, samples, rng, state_box=state_box,
                            control_box=control_box, method=method, substeps=substeps,
                            design=design)
    xlo, xhi = _box("state_box", state_box, plant.nx)
    ulo, uhi = _box("control_box", plant.control_bounds if control_box is None else control_box,
                    plant.nu)
    if design == "uniform":
        x = rng.uniform(xlo, xhi, size=(int(samples), plant.nx))
        u = rng.uniform(ulo, uhi, size=(int(samples), plant.nu))
    elif design == "halton":
        z = qmc.Halton(plant.nx + plant.nu, scramble=True, seed=rng).random(int(samples))
        lo, hi = np.r_[xlo, ulo], np.r_[xhi, uhi]
        z = lo + z * (hi - lo)  # qmc.scale refuses the lo == hi a fixed dimension needs
        x, u = z[:, :plant.nx], z[:, plant.nx:]
    else:
        raise ValueError(f"design: expected one of {DESIGNS}, got {design!r}")
    return step_transitions(plant, dt, x, u, method, substeps)


def _kept_in_box(plant: Plant, dt: float, samples: int, rng: np.random.Generator, *,
                 state_box, **options) -> Transitions:
    """``samples`` transitions that end inside ``state_box``, from batches of 4 ``samples``."""
    lo, hi = _box("state_box", state_box, plant.nx)
    kept, count = [], 0
    for _ in range(100):
        batch = auxiliary_transitions(plant, dt, 4 * int(samples), rng, state_box=state_box,
                                      **options)
        inside = np.flatnonzero(np.all((batch.x_next >= lo) & (batch.x_next <= hi), axis=1))
        kept.append(batch.subset(inside))
        count += inside.size
        if count >= samples:
            break
    else:
        raise ValueError("state_box: too few transitions end inside the box; widen it")
    return Transitions(*(np.concatenate([getattr(t, k) for t in kept])[:int(samples)]
                         for k in ("x", "u", "x_next")), dt)


def step_transitions(plant: Plant, dt: float, x: ArrayLike, u: ArrayLike, method: str = "rk4",
                     substeps: int = 1) -> Transitions:
    """One step of ``plant`` from each row of ``x`` (M, nx) under ``u`` (M, nu)."""
    x, u = np.asarray(x, float), np.asarray(u, float)
    step = plant.discretize(dt, method, substeps).map(x.shape[0])
    return Transitions(x, u, np.asarray(step(x.T, u.T)).T.reshape(x.shape), dt)
