"""Symbolic plants (CasADi SX): the bottom layer; imports nothing else of the project."""

from .maccepa import MaccepaParameters, maccepa
from .plant import Plant, check_finite
from .point_mass import point_mass
from .wrist import WristParameters, wrist

__all__ = ["Plant", "check_finite", "point_mass", "wrist", "WristParameters",
           "maccepa", "MaccepaParameters"]
