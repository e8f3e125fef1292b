"""One Plant object per parameter set and process.

Compiled solvers (ILQG passes, IPOPT NLPs) are cached per Plant object, so a study
that built a new plant for every trial would rebuild them every trial (0.5 s for
the wrist, 1.3 s for MACCEPA).
"""

from __future__ import annotations

import functools

import models
from models.plant import Plant

__all__ = ["wrist", "maccepa", "point_mass", "MACCEPA_ILQG_OPTIONS"]

# ILQG options for MACCEPA plans.  Its servo dynamics need the second-order terms of
# the dynamics: without them the hitting task stops unconverged at 200 iterations,
# with them it converges in 23-92.  The wrist is the other way round (with them it
# stops at 200, without in 57-92), so this is per plant, not an ILQG default.
MACCEPA_ILQG_OPTIONS = {"second_order": "rhs"}


@functools.lru_cache(maxsize=None)
def wrist(damping_scale: float = 1.0) -> Plant:
    return models.wrist(damping_scale=damping_scale)


@functools.lru_cache(maxsize=None)
def maccepa() -> Plant:
    return models.maccepa()


@functools.lru_cache(maxsize=None)
def point_mass(mass: float, input_scale: float = 1.0) -> Plant:
    return models.point_mass(mass, input_scale)
