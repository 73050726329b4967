"""README.md stays true: every ```python block runs, the two commands open it, and the CLI
reference names every command."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", README.read_text(), flags=re.S | re.M)


PYTHON = _blocks("python")


def test_readme_opens_with_the_two_commands():
    text = README.read_text()
    first = re.search(r"^```\n(.*?)^```", text, flags=re.S | re.M).group(1)
    lines = [line.split("#")[0].strip() for line in first.splitlines()]
    assert lines == ["make demo", "make test"]
    assert text.index(first) < text.index("```python")


def test_readme_has_python_examples():
    assert len(PYTHON) >= 3


@pytest.mark.parametrize("index", range(len(PYTHON)))
def test_readme_python_block_runs(index, tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    monkeypatch.chdir(tmp_path)
    code = compile(PYTHON[index], f"README.md python block {index + 1}", "exec")
    exec(code, {"__name__": f"readme_block_{index + 1}"})


def test_cli_reference_names_every_command():
    from aoaswarm.cli.main import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    table = README.read_text().split("## Command line", 1)[1].split("## Python", 1)[0]
    for name in sub.choices:
        assert f"| `{name}` |" in table, f"README CLI reference lacks `{name}`"


def test_gallery_images_exist_and_are_small():
    for rel in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", README.read_text()):
        p = README.parent / rel
        assert p.is_file(), rel
        assert p.stat().st_size < 200_000, f"{rel} is {p.stat().st_size} bytes"
    assert os.path.isdir(README.parent / "docs" / "img")
