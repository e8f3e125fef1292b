"""Optimal control: the shared cost basis, the problem, and its solvers."""

from .dms import solve_dms
from .features import CostBasis, eps_abs, hitting_basis, quadratic_basis
from .ilqg import solve_ilqg
from .problem import OCP, OCPResult, initial_controls

__all__ = ["CostBasis", "eps_abs", "hitting_basis", "quadratic_basis", "OCP", "OCPResult",
           "initial_controls", "solve_dms", "solve_ilqg"]
