"""Optimal control: the shared cost basis, the problem, and its solvers.

The cost basis is imported eagerly; the problem and the solvers (which need
:mod:`models`) load on first use, so that ``import ocp.features``, as the
model-free side of :mod:`mfal` does, does not load any plant code.
"""

from importlib import import_module

from .features import CostBasis, eps_abs, hitting_basis, quadratic_basis

__all__ = ["CostBasis", "eps_abs", "hitting_basis", "quadratic_basis", "OCP", "OCPResult",
           "initial_controls", "solve_dms", "solve_ilqg"]

_LAZY = {"OCP": "problem", "OCPResult": "problem", "initial_controls": "problem",
         "solve_dms": "dms", "solve_ilqg": "ilqg"}


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value  # later lookups skip this hook
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
