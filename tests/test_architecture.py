"""The paper's claim as a structural rule: mfal's model-free side never imports models/."""

import ast
from pathlib import Path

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
