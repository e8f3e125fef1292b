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
            assert not (name.startswith("models") or top == "models" and not name.startswith(".")), \
                f"{path.name} imports {name}"
            assert "model_based" not in name, f"{path.name} imports {name} (which needs models)"
