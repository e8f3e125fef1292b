"""Apprenticeship learning: MWAL with model-based and model-free value oracles.

Only modules named ``model_based*`` may import :mod:`models`; everything else here
sees data and the shared :class:`ocp.CostBasis` alone (the paper's claim).
"""

from .demonstrations import (Demonstrations, Transitions, feature_expectations,
                             load_demonstrations)

__all__ = ["Demonstrations", "Transitions", "feature_expectations", "load_demonstrations"]
