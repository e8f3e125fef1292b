"""The paper's claim as a structural rule: mfal's model-free side never imports models/."""

import ast
from pathlib import Path

import pytest

MFAL = Path(__file__).resolve().parent.parent / "mfal"


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = "." * node.level + (node.module or "")
            names.add(base)
            names.update(f"{base}.{a.name}" if node.module else f"{base}{a.name}"
                         for a in node.names)
    return names


def test_model_free_modules_import_nothing_from_models():
    checked = [p for p in sorted(MFAL.glob("*.py")) if not p.stem.startswith("model_based")]
    assert {"bases", "lspi", "model_free"} <= {p.stem for p in checked}
    for path in checked:
        for name in _imports(path):
            top = name.lstrip(".").split(".")[0]
            assert not (name.startswith("models")
                        or top == "models" and not name.startswith(".")), \
                f"{path.name} imports {name}"
            assert "model_based" not in name, f"{path.name} imports {name} (which needs models)"


def test_model_free_modules_load_no_plant_code_at_run_time():
    """The source rule above holds transitively: importing every model-free module (and
    running an oracle on data, LSTDf's and the planning one) leaves ``models`` unloaded, in a
    fresh interpreter."""
    import subprocess
    import sys

    names = sorted(p.stem for p in MFAL.glob("*.py")
                   if p.stem != "__init__" and not p.stem.startswith("model_based"))
    code = "\n".join([
        "import sys, numpy as np",
        *[f"import mfal.{n}" for n in names],
        "from mfal import ModelFreeOracle, Transitions",
        "from mfal.bases import Polynomial",
        "from ocp.features import quadratic_basis",
        "rng = np.random.default_rng(0)",
        "x, u = rng.normal(size=(8, 2)), rng.normal(size=(8, 1))",
        "data = Transitions(x, u, x + 0.1 * rng.normal(size=(8, 2)), 0.02)",
        "oracle = ModelFreeOracle(data, quadratic_basis(), Polynomial.paper_lqr(), x[:2], 2, "
        "(-1, 1))",
        "assert np.all(np.isfinite(oracle([0.8, 0.2])))",
        "from mfal.product_basis import GaussianGrid, QuadraticInControls",
        "grid = QuadraticInControls(GaussianGrid(([-3, -3], [3, 3]), 2), 1, (-1, 1))",
        "plan = ModelFreeOracle(data, quadratic_basis(), grid, x[:2], 2, (-1, 1), "
        "evaluation='plan')",
        "assert np.all(np.isfinite(plan([0.8, 0.2])))",
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'models'"
        " or m.startswith('mfal.model_based')))",
    ])
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=MFAL.parent, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "[]"


# -- the rule through other modules: an ocp module that needs models is off limits too --

ROOT = MFAL.parent
PACKAGES = ("models", "ocp", "mfal", "studies")


def _module_of(path: Path) -> str:
    return ".".join(path.relative_to(ROOT).with_suffix("").parts)


def _lazy_names(package: str) -> dict[str, str]:
    """A package's ``_LAZY`` table (name -> submodule) as ``ocp/__init__.py`` writes it."""
    init = ROOT / package / "__init__.py"
    for node in ast.walk(ast.parse(init.read_text())):
        if (isinstance(node, ast.Assign) and len(node.targets) == 1
                and getattr(node.targets[0], "id", None) == "_LAZY"):
            return ast.literal_eval(node.value)
    return {}


def _as_module(dotted: str) -> str | None:
    """The project module a dotted name loads (a package loads its ``__init__``)."""
    parts = dotted.split(".")
    if parts[0] not in PACKAGES:
        return None
    if (ROOT.joinpath(*parts).with_suffix(".py")).exists():
        return dotted
    if (ROOT.joinpath(*parts) / "__init__.py").exists():
        return dotted + ".__init__"
    return None


def module_imports(source: str, module: str) -> set[str]:
    """Every project module that ``source`` (dotted ``module``) loads, anywhere in it: plain
    and relative imports, names imported from a package (its submodule, or the module its
    lazy ``__getattr__`` loads for that name) and ``package.NAME`` on an imported package."""
    package = module.split(".")[:-1]
    found: set[str] = set()
    aliases: dict[str, str] = {}  # local name -> imported package
    for node in ast.walk(ast.parse(source)):
        targets: list[tuple[str, list[str]]] = []
        if isinstance(node, ast.Import):
            for a in node.names:
                targets.append((a.name, []))
                # "import ocp.features" binds ocp itself: ocp.OCP then reaches the package
                aliases[a.asname or a.name.split(".")[0]] = a.name if a.asname else \
                    a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom):
            base = (node.module or "") if node.level == 0 else ".".join(
                package[:len(package) - (node.level - 1)] + ([node.module] if node.module else []))
            targets.append((base, [a.name for a in node.names]))
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                and node.value.id in aliases:
            targets.append((aliases[node.value.id], [node.attr]))
        for dotted, names in targets:
            if _as_module(dotted):
                found.add(_as_module(dotted))
            lazy = _lazy_names(dotted) if _as_module(dotted) == dotted + ".__init__" else {}
            if "*" in names:  # a star import reads __all__, which names the lazy ones too
                names = [n for n in names if n != "*"] + list(lazy)
            for name in names:
                sub = _as_module(f"{dotted}.{name}")
                if sub:
                    found.add(sub)
                elif name in lazy:
                    found.add(_as_module(f"{dotted}.{lazy[name]}"))
    return found


def _graph() -> dict[str, set[str]]:
    return {_module_of(p): module_imports(p.read_text(), _module_of(p))
            for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def needs_models(graph: dict[str, set[str]]) -> set[str]:
    """The modules that load ``models`` directly or through others."""
    reach = {m for m in graph if m.split(".")[0] == "models"}
    grown = True
    while grown:
        new = {m for m, deps in graph.items() if deps & reach} - reach
        reach |= new
        grown = bool(new)
    return reach


def _model_free(module: str) -> bool:
    return module.startswith("mfal.") and not module.split(".")[1].startswith("model_based")


def test_model_free_modules_reach_no_models_through_other_modules():
    graph = _graph()
    reach = needs_models(graph)
    # the closure sees the arrows that exist: the solvers need the plants, features do not
    assert {"ocp.problem", "ocp.dms", "ocp.ilqg", "mfal.model_based"} <= reach
    assert "ocp.features" not in reach and "ocp.__init__" not in reach
    bad = {m: _chain(graph, m) for m in graph if _model_free(m) and m in reach}
    assert not bad, "model-free modules load plant code: " + "; ".join(
        " -> ".join(chain) for chain in bad.values())


def _chain(graph: dict[str, set[str]], start: str) -> list[str]:
    """A shortest import chain from ``start`` to a models module (breadth first)."""
    paths, queue = {start: [start]}, [start]
    while queue:
        m = queue.pop(0)
        if m.split(".")[0] == "models":
            return paths[m]
        for d in sorted(graph.get(m, ())):
            if d not in paths:
                paths[d] = paths[m] + [d]
                queue.append(d)
    return [start]


@pytest.mark.parametrize("source, expected", [
    ("def f():\n    from ocp.problem import OCP\n", {"ocp.problem"}),
    ("import ocp as o\n\ndef f():\n    return o.OCP\n", {"ocp.__init__", "ocp.problem"}),
    ("import ocp\nx = ocp.solve_ilqg\n", {"ocp.__init__", "ocp.ilqg"}),
    ("from ocp import solve_dms\n", {"ocp.__init__", "ocp.dms"}),
    ("from ocp import features\n", {"ocp.__init__", "ocp.features"}),
    ("from ocp.features import CostBasis\n", {"ocp.features"}),
    ("from .model_based import ModelBasedOracle\n", {"mfal.model_based"}),
    ("import ocp.features\n\ndef f():\n    return ocp.solve_ilqg\n",
     {"ocp.features", "ocp.__init__", "ocp.ilqg"}),
    ("from ocp import *\n", {"ocp.__init__", "ocp.problem", "ocp.dms", "ocp.ilqg"}),
    ("import numpy as np\nx = np.linalg\n", set()),
])
def test_the_module_resolver_sees_indirect_and_lazy_imports(source, expected):
    """The two ways a reviewer slipped plant code past the direct rule are caught."""
    assert module_imports(source, "mfal.lspi") == expected
    reach = needs_models({**_graph(), "mfal.lspi": module_imports(source, "mfal.lspi")})
    assert ("mfal.lspi" in reach) == bool(expected & {"ocp.problem", "ocp.dms", "ocp.ilqg",
                                                      "mfal.model_based"})
