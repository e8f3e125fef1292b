"""The architecture's one-way arrows: models -> ocp -> mfal -> studies, never back.

Every module of the four packages is parsed with ``ast`` (nothing is imported), and
each import, absolute, relative or through ``importlib.import_module("...")``, is
resolved to the project package it reaches.  Model-free code (mfal modules other than
``model_based*``) must not touch a dynamics model, so it imports nothing from models.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("models", "ocp", "mfal", "studies")  # each may import only from those before it


def imported_packages(source: str, module: str) -> set[str]:
    """Top-level packages imported by ``source``, the text of dotted module ``module``.

    ``module`` is e.g. ``"ocp.dms"`` or ``"ocp.__init__"``; relative imports are
    resolved against its package.
    """
    package = module.split(".")[:-1]
    found: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                found.add(node.module.split(".")[0])
            else:
                base = package[:len(package) - (node.level - 1)]
                target = base + (node.module.split(".") if node.module else [])
                if target:
                    found.add(target[0])
                else:  # "from .. import x" at the top: x itself is the package
                    found.update(alias.name for alias in node.names)
        elif (isinstance(node, ast.Call) and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)
              and ((isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
                   or (isinstance(node.func, ast.Name)
                       and node.func.id in ("__import__", "import_module")))):
            found.add(node.args[0].value.lstrip(".").split(".")[0])
    return found & set(LAYERS)


def forbidden_imports(module: str) -> set[str]:
    """Project packages that ``module`` must not import."""
    layer = module.split(".")[0]
    forbidden = set(LAYERS[LAYERS.index(layer) + 1:])
    if layer == "mfal" and not module.split(".")[1].startswith("model_based"):
        forbidden.add("models")
    return forbidden


def project_modules() -> list[tuple[str, Path]]:
    modules = []
    for layer in LAYERS:
        for path in sorted((ROOT / layer).rglob("*.py")):
            dotted = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            modules.append((dotted, path))
    return modules


MODULES = project_modules()


def test_the_scan_sees_the_packages():
    names = {m for m, _ in MODULES}
    for expected in ("models.plant", "models.wrist", "ocp.features", "ocp.dms", "ocp.problem",
                     "mfal.__init__", "studies.__init__"):
        assert expected in names
    # ocp really does import models, so the resolver sees the arrows that exist
    problem = (ROOT / "ocp" / "problem.py").read_text()
    assert imported_packages(problem, "ocp.problem") == {"models", "ocp"}


@pytest.mark.parametrize("module, path", MODULES, ids=[m for m, _ in MODULES])
def test_imports_only_point_down(module, path):
    bad = imported_packages(path.read_text(encoding="utf-8"), module) & forbidden_imports(module)
    assert not bad, (f"{module} imports {sorted(bad)}: "
                     "arrows must run models -> ocp -> mfal -> studies")


@pytest.mark.parametrize("source, module, expected", [
    ("import ocp.dms\n", "models.plant", {"ocp"}),
    ("from mfal.lspi import lspi\n", "ocp.dms", {"mfal"}),
    ("from ..studies import cli\n", "mfal.mwal", {"studies"}),
    ("from .. import models\n", "mfal.lspi", {"models"}),
    ("from .plant import Plant\n", "models.wrist", {"models"}),
    ("from .sub.deep import x\n", "studies.report", {"studies"}),
    ("def f():\n    import importlib\n    return importlib.import_module('studies.cli')\n",
     "ocp.dms", {"studies"}),
    ("import numpy as np\nimport casadi\nfrom scipy import linalg\n", "models.plant", set()),
])
def test_resolver_finds_every_kind_of_import(source, module, expected):
    assert imported_packages(source, module) == expected


@pytest.mark.parametrize("module, forbidden", [
    ("models.plant", {"ocp", "mfal", "studies"}),
    ("ocp.dms", {"mfal", "studies"}),
    ("mfal.lspi", {"studies", "models"}),
    ("mfal.model_based", {"studies"}),
    ("mfal.model_based_ilqg", {"studies"}),
    ("studies.cli", set()),
])
def test_forbidden_sets(module, forbidden):
    assert forbidden_imports(module) == forbidden
