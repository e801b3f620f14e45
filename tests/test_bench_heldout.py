"""benchmarks/bench_heldout.py: the row of all folders together weighs each folder by its
seedlings and counts the empty calls of all of them."""

from __future__ import annotations

import pytest


@pytest.fixture
def bench(benchmark_module):
    return benchmark_module("bench_heldout")


def _result(seedlings, ref, region, edge, edge_acc, empty, called, found, clear=None,
            clear_region=None):
    return {"accuracy": {"0.25": ref, "0.40": ref / 2},
            "accuracy_region": {"0.25": region, "0.40": region / 2},
            "edge_accuracy": edge_acc, "truth_clear": clear, "truth_clear_region": clear_region,
            "counts": {"seedlings": seedlings, "edge": edge, "empty": empty,
                       "called_empty": called, "empty_found": found}}


def test_the_pooled_row_weighs_folders_by_their_seedlings(bench):
    # 300 seedlings at 60 % and 100 at 100 %: 280 of 400 = 70 %, not the folders' mean 80 %.
    # Empty calls: 3 of 4 calls right, 3 of 5 empty cells found; edge cells 1 of 2 + 0 of 0.
    # Collision-free best grasps: 150 + 100 of 400; and region hits: 90 + 90 of 400.
    a = _result(300, 0.6, 0.8, 2, 0.5, 4, 3, 2, 0.5, 0.3)
    b = _result(100, 1.0, 0.4, 0, None, 1, 1, 1, 1.0, 0.9)
    row = bench.pooled("w.pt", [a, b])
    assert row == ("w.pt", "all", 400, "70.0 %", "35.0 %", "70.0 %", "35.0 %", "50.0 %",
                   "75.0 %", "60.0 %", "62.5 %", "45.0 %")
    none = bench.pooled("w.pt", [_result(10, 0.5, 0.5, 0, None, 0, 0, 0)])
    assert none[-5:] == ("n/a", "n/a", "n/a", "n/a", "n/a")
    # One folder that could not be checked leaves the pooled truth figures unknown.
    assert bench.pooled("w.pt", [a, _result(10, 0.5, 0.5, 0, None, 0, 0, 0)])[-2:] == (
        "n/a", "n/a")
