"""Imports flow one way (DESIGN section 11): every import statement of the package, resolved.

The scan reads each module's syntax tree (imports inside functions included, so a circle
hidden by a lazy import is found too) and resolves relative imports against the module's own
package.
"""

import ast
from pathlib import Path

import pytest

import aoaswarm

ROOT = Path(aoaswarm.__file__).parent

#: subpackage -> packages it must never import (at any depth, lazily or not)
FORBIDDEN = {
    "planners": ("aoaswarm.learning", "aoaswarm.sim", "aoaswarm.experiments", "aoaswarm.cli"),
    "core": (
        "aoaswarm.planners",
        "aoaswarm.learning",
        "aoaswarm.sim",
        "aoaswarm.experiments",
        "aoaswarm.cli",
    ),
}


def _module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(path: Path, root: Path = ROOT) -> list[tuple[int, str]]:
    """``(line, absolute module name)`` of every import in the file ``path`` under ``root``."""
    name = _module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            # ``from . import x`` may import the submodule x
            out += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
    return out


def violations(subpackage: str) -> list[str]:
    bad = []
    for path in sorted((ROOT / subpackage).rglob("*.py")):
        for line, mod in imported_modules(path):
            for forbidden in FORBIDDEN[subpackage]:
                if mod == forbidden or mod.startswith(forbidden + "."):
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports {mod}")
    return bad


@pytest.mark.parametrize("subpackage", sorted(FORBIDDEN))
def test_lower_layers_never_import_upper_ones(subpackage):
    assert violations(subpackage) == []


def test_the_scan_finds_a_lazy_relative_import(tmp_path):
    """The check can fail: a function-level ``from ...learning import x`` is resolved."""
    found = [m for _, m in imported_modules(ROOT / "planners" / "dcag" / "planner.py")]
    assert "aoaswarm.planners.base.Planner" in found  # relative import resolved
    src = tmp_path / "aoaswarm" / "planners" / "dcag" / "x.py"
    src.parent.mkdir(parents=True)
    src.write_text("def f():\n    from ...learning.train import train\n")
    assert [m for _, m in imported_modules(src, tmp_path / "aoaswarm")] == [
        "aoaswarm.learning.train.train"
    ]
