"""`make demo` shows what a machine could do: its tray is verified with depth images (the
gantry-head camera and the tray camera's survey), not with the simulator's own meshes."""

from __future__ import annotations

import shlex
from pathlib import Path

from transplanter.cli import attach_values, build_parser
from transplanter.commands import simulate

MAKEFILE = Path(__file__).resolve().parents[1] / "Makefile"


def recipe(target: str) -> list[str]:
    """The command lines of a Makefile target (tab-indented lines under `target:`)."""
    lines = MAKEFILE.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"{target}:"))
    out = []
    for line in lines[start + 1:]:
        if not line.startswith("\t"):
            break
        out.append(line.strip())
    return out


def test_demo_simulates_with_depth_verification_from_the_head_camera():
    (line,) = [c for c in recipe("demo") if " simulate " in f" {c} "]
    argv = shlex.split(line)
    argv = argv[argv.index("simulate"):]
    scenario = simulate.load(build_parser().parse_args(attach_values(argv)))
    assert scenario.verify == "depth"
    assert scenario.depth_source == "head"
    assert scenario.perception.mode == "lrgn"
