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


def module_imports() -> dict[str, set[str]]:
    """{module: the house's modules it imports} for every module of planning, sim and
    transplanter (every import statement, inside functions and TYPE_CHECKING blocks too)."""
    files = {".".join(f.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__"): f
             for layer in ("planning", "sim", "transplanter")
             for f in (ROOT / layer).rglob("*.py")}
    graph = {}
    for name, path in files.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                deps.update({node.module} | {f"{node.module}.{a.name}" for a in node.names})
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names)
        graph[name] = (deps & set(files)) - {name}
    return graph


def test_no_import_cycle():
    """No module reaches itself through the modules it imports (sim.world grows seedlings and
    sim.labels labels the grown tray: neither imports the other back)."""
    graph = module_imports()
    assert graph["sim.labels"] >= {"sim.world"} and "sim.labels" not in graph["sim.world"]
    done: set[str] = set()

    def visit(name: str, path: tuple[str, ...]) -> None:
        assert name not in path, f"import cycle: {' -> '.join(path[path.index(name):])} -> {name}"
        if name in done:
            return
        for dep in sorted(graph[name]):
            visit(dep, (*path, name))
        done.add(name)

    for name in sorted(graph):
        visit(name, ())


def test_the_plain_policy_imports_no_drake():
    """The tray's perception step and planner, the empty-cell overrule and the registrations
    are plain Python: importing them loads no pydrake (the LeafSystems around them do)."""
    import os
    import subprocess
    import sys

    plain = ("transplanter.tray_perception", "transplanter.tray_planner",
             "transplanter.tray_registration", "transplanter.head_camera",
             "planning.empty_cells")
    code = (f"import sys\nfor m in {plain!r}: __import__(m)\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'pydrake'))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         check=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.stdout.strip() == "[]"
