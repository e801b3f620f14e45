"""The house's rules (docs/DESIGN.md): imports run downward only, transplanter -> sim ->
planning; planning imports neither Drake nor torch, sim no torch, perception neither Drake nor
the simulator. Read from the source, every import statement, inside functions too."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

FORBIDDEN = {
    "planning": {"pydrake", "torch", "sim", "transplanter"},
    "sim": {"torch", "transplanter"},
    "transplanter/perception": {"pydrake", "sim"},
}


def imported(path: Path) -> set[str]:
    """The top-level package of every absolute import in the file."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_imports_run_downward(layer):
    files = sorted((ROOT / layer).rglob("*.py"))
    assert files
    wrong = {str(f.relative_to(ROOT)): sorted(imported(f) & FORBIDDEN[layer]) for f in files}
    assert not {f: w for f, w in wrong.items() if w}
