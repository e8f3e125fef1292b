"""Apprenticeship learning: MWAL with model-based and model-free value oracles.

Only modules named ``model_based*`` may import :mod:`models`; everything else here
sees data and the shared :class:`ocp.CostBasis` alone (the paper's claim).  So
``mfal.model_based`` is imported explicitly, never from here.
"""

from .demonstrations import (Demonstrations, Transitions, feature_expectations,
                             load_demonstrations)
from .model_free import ModelFreeOracle
from .mwal import MWALResult, mwal

__all__ = ["Demonstrations", "Transitions", "feature_expectations", "load_demonstrations",
           "ModelFreeOracle", "MWALResult", "mwal"]
