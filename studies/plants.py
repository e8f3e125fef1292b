"""One Plant object per parameter set and process.

Compiled solvers (ILQG passes, IPOPT NLPs) are cached per Plant object, so a study
that built a new plant for every trial would rebuild them every trial (0.5 s for
the wrist, 1.3 s for MACCEPA).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

import models
from models.plant import Plant
from ocp import OCP, CostBasis, OCPResult

__all__ = ["wrist", "maccepa", "point_mass", "MACCEPA_ILQG_OPTIONS", "planned_behaviour",
           "wrist_starts", "maccepa_starts"]

# ILQG options for MACCEPA plans.  Its servo dynamics need the second-order terms of
# the dynamics: without them the hitting task stops unconverged at 200 iterations,
# with them it converges in 23-92.  The wrist is the other way round (with them it
# stops at 200, without in 57-92), so this is per plant, not an ILQG default.
MACCEPA_ILQG_OPTIONS = {"second_order": "rhs"}


@functools.lru_cache(maxsize=None)
def wrist(damping_scale: float = 1.0) -> Plant:
    """The wrist plant (:func:`models.wrist`), one object per ``damping_scale``."""
    return models.wrist(damping_scale=damping_scale)


@functools.lru_cache(maxsize=None)
def maccepa() -> Plant:
    """The MACCEPA plant (:func:`models.maccepa`), one object per process."""
    return models.maccepa()


@functools.lru_cache(maxsize=None)
def point_mass(mass: float, input_scale: float = 1.0) -> Plant:
    """The point-mass plant (:func:`models.point_mass`), one object per parameter set."""
    return models.point_mass(mass, input_scale)


def wrist_starts(settings: dict) -> np.ndarray:
    """The wrist's start states ``(q, qdot)`` at rest, from ``settings["starts_deg"]``."""
    return np.array([[np.deg2rad(q), 0.0] for q in settings["starts_deg"]])


def maccepa_starts(settings: dict) -> np.ndarray:
    """MACCEPA's start states at rest (joint and motors at the same angle), from
    ``settings["starts_deg"]``."""
    return np.array([[np.deg2rad(q), 0.0, np.deg2rad(q), 0.0, 0.0, 0.0]
                     for q in settings["starts_deg"]])


def planned_behaviour(plant: Plant, basis: CostBasis, weights: ArrayLike, starts: ArrayLike,
                      dt: float, horizon: int, solve: Callable[..., OCPResult],
                      options: dict, true_weights: ArrayLike, target_deg: float,
                      label: str) -> tuple[dict, np.ndarray]:
    """Plan ``plant`` under ``weights`` from each start; score the plans (Fig. 3d/e, 4d).

    Returns the metrics ``cost_<label>`` (under ``true_weights``), ``hit_error_<label>``
    [deg], ``impact_velocity_<label>`` [rad/s], ``effort_<label>`` and
    ``plans_converged_<label>``, means over the starts, and the planned angles
    (starts, N + 1) [deg].
    """
    xis, qs, ok = [], [], True
    for x0 in starts:
        r = solve(OCP(plant, basis, weights, x0, dt, horizon), **options)
        ok &= r.success
        xis.append(r.features)
        qs.append(np.rad2deg(r.x[:, 0]))
    xis, qs = np.array(xis), np.array(qs)
    return {f"cost_{label}": float(np.mean(xis @ np.asarray(true_weights))),
            f"hit_error_{label}": float(np.mean(np.abs(qs[:, -1] - target_deg))),
            f"impact_velocity_{label}": float(np.mean(-xis[:, 1])),
            f"effort_{label}": float(np.mean(xis[:, 2])),
            f"plans_converged_{label}": float(ok)}, qs
