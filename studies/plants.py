"""One Plant object per parameter set and process.

Compiled solvers (ILQG passes, IPOPT NLPs) are cached per Plant object, so a study
that built a new plant for every trial would rebuild them every trial (0.5 s for
the wrist, 1.3 s for MACCEPA).
"""

from __future__ import annotations

import functools

import models
from models.plant import Plant

__all__ = ["wrist", "maccepa", "point_mass"]


@functools.lru_cache(maxsize=None)
def wrist(damping_scale: float = 1.0) -> Plant:
    return models.wrist(damping_scale=damping_scale)


@functools.lru_cache(maxsize=None)
def maccepa() -> Plant:
    return models.maccepa()


@functools.lru_cache(maxsize=None)
def point_mass(mass: float, input_scale: float = 1.0) -> Plant:
    return models.point_mass(mass, input_scale)
