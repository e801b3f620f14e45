"""The results page: a benchmark rewrites its own section between marker comments, atomically,
and keeps the rest of the page."""

from __future__ import annotations

from argparse import Namespace
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def page(benchmark_module):
    return benchmark_module("results_page")


def test_a_section_is_replaced_between_its_markers_and_the_rest_kept(page):
    text = ("# Results\n\nby hand\n\n<!-- results:system -->\nold table\n<!-- /results:system -->"
            "\n\nafter\n<!-- results:depth -->\ndepth\n<!-- /results:depth -->\n")
    new = page.replace_section(text, "system", "new\ntable\n")
    assert new == text.replace("old table", "new\ntable")
    assert page.replace_section(new, "system", "new\ntable") == new  # idempotent


def test_a_missing_section_is_appended_and_broken_markers_refused(page):
    assert page.replace_section("# Results\n", "depth", "x") == (
        "# Results\n\n<!-- results:depth -->\nx\n<!-- /results:depth -->\n")
    begin, end = page.markers("depth")
    for broken in (f"{begin}\nx\n", f"{end}\nx\n{begin}\n", f"{begin}{begin}x{end}"):
        with pytest.raises(ValueError, match="depth"):
            page.replace_section(broken, "depth", "y")


def test_write_section_rewrites_the_file_atomically(page, tmp_path):
    path = tmp_path / "docs" / "results.md"
    page.write_section(path, "system", "one")
    page.write_section(path, "depth", "two")
    page.write_section(path, "system", "three")
    text = path.read_text()
    assert "three" in text and "two" in text and "one" not in text
    assert [p.name for p in path.parent.iterdir()] == ["results.md"]


def test_the_benchmarks_sections_are_tables_with_their_command(page):
    import bench_depth
    import bench_system

    args = Namespace(tray_type=128, seed=0, repeats=3)
    rows = [("fixed", "off", 0.5, 128, 122), ("lrgn", "depth", 8.0, 128, 122),
            ("lrgn", "truth", None, 0, 0)]
    text = bench_system.results_section(args, rows, baseline=256.0)
    assert "`python benchmarks/bench_system.py --tray-type 128 --seed 0 --repeats 3` on " in text
    assert "| fixed | off | 122 / 128 | 256 | 1x |" in text
    assert "| lrgn | depth | 122 / 128 | 16.0 | 0.0625x |" in text
    assert "(no LRGN weights)" in text

    args = Namespace(trays=3, tray_type=128, seed=0, candidates=5, no_overhead=True)
    stats = {"head": {"grasps": 10, "truth_ok": 8, "fa": 0, "fr": 2, "cells": 4, "cells_ok": 3}}
    margin = bench_depth.margin_rows([0.0001, -0.0002, 0.00023])
    text = bench_depth.results_section(args, ["head"], stats, [("head: whole grasp", 0.022)],
                                       base=0.001, margin=margin)
    assert "--candidates 5 --no-overhead` on " in text
    assert "| largest (truly nearer than seen) | 0.230 |" in text
    assert "| median head - truth clearance | 0.100 |" in text
    assert "| head | 10 | 8 | 0 | 25.0% | 75.0% |" in text
    assert "| head: whole grasp | 22.00 | 22.0 |" in text


def test_the_projects_page_has_both_sections_once(page):
    text = (ROOT / "docs" / "results.md").read_text()
    for name in ("system", "depth"):
        assert page.replace_section(text, name, "x").count(page.markers(name)[0]) == 1


def test_publish_prints_the_table_and_writes_its_section_only_when_asked(page, tmp_path, capsys):
    path = tmp_path / "results.md"
    page.publish("| a |\n|---|", None, "memory")
    assert "| a |" in capsys.readouterr().out and not path.exists()
    page.publish("| b |\n|---|", path, "memory")
    text = path.read_text()
    assert "<!-- results:memory -->\n| b |" in text and "| a |" not in text
