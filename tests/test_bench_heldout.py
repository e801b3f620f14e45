"""benchmarks/bench_heldout.py: the row of all folders together weighs each folder by its
seedlings and counts the empty calls of all of them."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture
def bench(benchmark_module):
    return benchmark_module("bench_heldout")


def _result(seedlings, ref, region, edge, edge_acc, empty, called, found, clear=None,
            clear_region=None, off=0, off_acc=None):
    return {"accuracy": {"0.25": ref, "0.40": ref / 2},
            "accuracy_region": {"0.25": region, "0.40": region / 2},
            "edge_accuracy": edge_acc, "truth_clear": clear, "truth_clear_region": clear_region,
            "edge_accuracy_region": None if edge_acc is None else 1.0,
            "off_centre_accuracy": off_acc,
            "off_centre_accuracy_region": None if off_acc is None else 2 * off_acc,
            "empty_precision": found / called if called else None,
            "empty_recall": found / empty if empty else None,
            "counts": {"seedlings": seedlings, "edge": edge, "off_centre": off, "empty": empty,
                       "called_empty": called, "empty_found": found}}


def test_the_pooled_row_weighs_folders_by_their_seedlings(bench):
    # 300 seedlings at 60 % and 100 at 100 %: 280 of 400 = 70 %, not the folders' mean 80 %.
    # Empty calls: 3 of 4 calls right, 3 of 5 empty cells found; edge cells 1 of 2 + 0 of 0.
    # Collision-free best grasps: 150 + 100 of 400; and region hits: 90 + 90 of 400.
    # Off-centre stems: 10 at 20 % (region 40 %) and 30 at 40 % (80 %): 35 / 70 %.
    a = _result(300, 0.6, 0.8, 2, 0.5, 4, 3, 2, 0.5, 0.3, off=10, off_acc=0.2)
    b = _result(100, 1.0, 0.4, 0, None, 1, 1, 1, 1.0, 0.9, off=30, off_acc=0.4)
    row = bench.pooled("w.pt", [a, b])
    assert row == ("w.pt", "all", 400, "70.0 %", "35.0 %", "70.0 %", "35.0 %", "50.0 / 100.0 %",
                   "35.0 / 70.0 %", "75.0 %", "60.0 %", "62.5 %", "45.0 %")
    assert bench.row("w.pt", Path("nowhere"), a)[7:9] == ("50.0 / 100.0 %", "20.0 / 40.0 %")
    none = bench.pooled("w.pt", [_result(10, 0.5, 0.5, 0, None, 0, 0, 0)])
    assert none[-6:] == ("n/a", "n/a", "n/a", "n/a", "n/a", "n/a")
    # One folder that could not be checked leaves the pooled truth figures unknown.
    assert bench.pooled("w.pt", [a, _result(10, 0.5, 0.5, 0, None, 0, 0, 0)])[-2:] == (
        "n/a", "n/a")
