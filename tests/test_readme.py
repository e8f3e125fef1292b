"""The README's Python code blocks run as written, so the user's door never rots."""

import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from studies.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_python_examples():
    assert BLOCKS, "README.md has no ```python blocks"


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_block_runs(index, tmp_path, monkeypatch):
    """Block ``index`` after the blocks above it, in one namespace, as a reader runs them
    (in a fresh folder: the study block writes results/)."""
    monkeypatch.chdir(tmp_path)
    scope = {"__name__": "readme"}
    for i in range(index + 1):
        exec(compile(BLOCKS[i], f"README.md[block {i}]", "exec"), scope)


def test_recordings_guide_runs_in_order_on_simulated_files(tmp_path, monkeypatch):
    """docs/recordings.md's examples, one namespace, on the simulated experiment in data/."""
    from studies.recordings_sim import write_simulated_recordings

    guide = ROOT / "docs" / "recordings.md"
    blocks = re.findall(r"```python\n(.*?)```", guide.read_text(), flags=re.S)
    assert len(blocks) == 5
    monkeypatch.chdir(tmp_path)
    write_simulated_recordings("data/", seed=0)
    scope = {"__name__": "guide"}
    for i, block in enumerate(blocks):
        exec(compile(block, f"docs/recordings.md[block {i}]", "exec"), scope)
    assert scope["eD"].x.shape[0] == 5 and scope["labels"] == ["10", "0", "-10", "-20", "-30"]
    result = scope["result"]
    assert len(result.train_index) == 900 and len(result.test_index) == 200
    assert 0 <= result.retries <= 5 and np.isfinite(result.score)
    learnt = scope["learnt"]
    assert learnt.channels == ("u1", "u3") and learnt.demonstrations.u.shape[-1] == 2
    np.testing.assert_allclose(learnt.weights.sum(), 1.0, atol=1e-12)
    assert learnt.mwal.iterations <= 100 and np.isfinite(learnt.td_error)
    assert scope["behaviour"]["plans_converged_maccepa"] == 1.0
    assert scope["angles"].shape == (5, 13)


def _quick_start() -> list[str]:
    section = README.read_text().split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return [b.strip() for b in re.findall(r"```bash\n(.*?)```", section, flags=re.S)]


def test_readme_quick_start_commands_are_what_ci_and_the_cli_run():
    main_job, tests = _quick_start()
    assert main_job == 'pip install -e ".[dev]" && mfal reproduce --quick'
    assert tests == 'pip install -e ".[dev]" && pytest'
    # CI runs the README's test command (quietly)
    ci = (ROOT / ".ci" / "run").read_text()
    assert 'pip install -e ".[dev]" && pytest -q' in ci
    # the entry point is installed under the name the README uses, and parses the command
    assert 'mfal = "studies.cli:main"' in (ROOT / "pyproject.toml").read_text()
    args = build_parser().parse_args(shlex.split(main_job.split("&& ", 1)[1])[1:])
    assert args.command == "reproduce" and args.quick and args.out == "results"


def _synopsis() -> list[list[str]]:
    """The README's CLI synopsis, one token list per command (continuation lines joined)."""
    section = README.read_text().split("## Command line", 1)[1]
    text = re.search(r"```text\n(.*?)```", section, flags=re.S).group(1)
    commands: list[list[str]] = []
    for line in text.splitlines():
        tokens = re.findall(r"--[a-z0-9-]+|\{[a-z,-]+\}|^mfal \w+", line.strip())
        if line.startswith("mfal "):
            commands.append(tokens)
        elif commands:
            commands[-1] += tokens
    return commands


def test_readme_cli_synopsis_matches_the_parser():
    parser = build_parser()
    subparsers = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    commands = _synopsis()
    assert [c[0].split()[1] for c in commands] == list(subparsers.choices)
    for tokens in commands:
        sub = subparsers.choices[tokens[0].split()[1]]
        flags = {o for a in sub._actions for o in a.option_strings} - {"-h", "--help"}
        documented = {t for t in tokens[1:] if t.startswith("--")}
        assert documented == flags, (tokens[0], documented ^ flags)
        positional = [a for a in sub._actions if not a.option_strings]
        for choice in (t for t in tokens[1:] if t.startswith("{")):
            assert any(set(choice[1:-1].split(",")) == set(a.choices) for a in positional)


@pytest.mark.slow  # about 80 s on 2 cores: CI skips it; run with -m slow
def test_readme_main_job_writes_the_report(tmp_path):
    assert main(["reproduce", "--quick", "--out", str(tmp_path)]) == 0
    report = (tmp_path / "report.md").read_text()
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report)
    assert len(figures) >= 4
    for name in figures:
        assert (tmp_path / name).stat().st_size > 10_000, name


def _anchor(heading: str) -> str:
    """GitHub's anchor of a markdown heading: lower case, punctuation dropped, spaces to '-'."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


@pytest.mark.parametrize("doc", ["README.md", "docs/evidence.md", "docs/recordings.md"])
def test_local_links_resolve(doc):
    """Every relative link of the user's docs names an existing file, and its #anchor a heading."""
    path = ROOT / doc
    links = re.findall(r"\]\(([^)\s]+)\)", path.read_text())
    local = [link for link in links if not re.match(r"[a-z]+://", link)]
    for link in local:
        target, _, anchor = link.partition("#")
        file = (path.parent / target).resolve() if target else path
        assert file.is_file(), f"{doc}: link {link!r}: no file {file}"
        if anchor:
            headings = re.findall(r"^#+ (.+)$", file.read_text(), flags=re.M)
            assert anchor in {_anchor(h) for h in headings}, f"{doc}: link {link!r}: no heading"
