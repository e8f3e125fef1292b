"""The README's Python code blocks run as written, so the user's door never rots."""

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_python_examples():
    assert BLOCKS, "README.md has no ```python blocks"


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_block_runs(index):
    exec(compile(BLOCKS[index], f"README.md[block {index}]", "exec"), {"__name__": "readme"})


def test_readme_quick_start_commands():
    text = README.read_text()
    assert 'pip install -e ".[dev]" && mfal reproduce --quick' in text
    assert 'pip install -e ".[dev]" && pytest' in text
