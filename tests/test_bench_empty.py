"""benchmarks/bench_empty.py: the counts of "empty" calls, and a tray where the full system's
surface check can only take calls away from the network's."""

from __future__ import annotations

import pytest


@pytest.fixture
def bench(benchmark_module):
    return benchmark_module("bench_empty")


def test_calls_count_precision_and_recall(bench):
    truth = [True, True, False, False, False, True]
    called = [True, False, True, False, False, True]
    r = bench.calls(truth, called)
    assert r == {"seedlings_called_empty": 1, "empty_found": 2, "precision": 2 / 3,
                 "recall": 2 / 3}
    none = bench.calls([False, False], [False, False])
    assert none["precision"] is None and none["recall"] is None
    assert bench.pct(None) == "n/a" and bench.pct(0.5) == "50.0 %"


def test_the_surface_check_only_overrules_empty_calls(bench, tmp_path, capsys):
    page = tmp_path / "results.md"
    png = tmp_path / "calls.png"
    assert bench.main(["--standards", "32", "--trays", "1", "--no-progress",
                       "--results", str(page), "--png", str(png)]) == 0
    rows = [line for line in page.read_text().splitlines() if line.startswith("| 32 |")]
    assert len(rows) == 2  # the calls, and what the survey shows
    cells = [c.strip() for c in rows[0].strip("|").split("|")]
    seedlings, empty = int(cells[2]), int(cells[3])
    assert seedlings + empty == 32 and empty >= 1
    net_wrong, net_found, check_wrong, check_found = map(int, (cells[4], cells[5], cells[7],
                                                               cells[8]))
    assert check_wrong <= net_wrong and check_found <= net_found <= empty
    # What the survey shows of every cell: the same cells; no empty cell shows a surface as low
    # as a stem (the lowest one over an empty cell stands above the stem height).
    s = [c.strip() for c in rows[1].strip("|").split("|")]
    assert (int(s[1]), int(s[5])) == (seedlings, empty)
    central, stem, neither = int(s[2]), int(s[3]), int(s[4])
    assert max(central, stem) <= seedlings - neither and central + stem + neither >= seedlings
    assert int(s[7]) == 0 and (s[8] == "none" or float(s[8]) > 12.0)
    # --png draws every cell that either call gets wrong, one 350 px tile each, 4 a row.
    wrong = net_wrong + empty - check_found
    assert f"bench_empty: {wrong} wrong calls" in capsys.readouterr().out
    assert png.is_file() == (wrong > 0)
    if wrong:
        import cv2

        h, w = cv2.imread(str(png)).shape[:2]
        assert w == 4 + 4 * 354
        assert h == 4 + -(-wrong // 4) * 354


def test_bad_arguments_are_refused(bench):
    with pytest.raises(SystemExit):
        bench.main(["--standards", "33"])
    with pytest.raises(SystemExit):
        bench.main(["--standards", "32", "50", "--trays", "1", "2", "3"])
    with pytest.raises(SystemExit):
        bench.main(["--standards", "32", "--png", "calls.jpg"])
