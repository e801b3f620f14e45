"""benchmarks/bench_picks.py counts where a tray's picks came from and checks them on the truth."""

from __future__ import annotations

import numpy as np
import pytest

from planning.grasp import TrayGrasp
from sim.labels import grasp_clear, oracle_grasp
from sim.world import WorldConfig, grow_tray
from transplanter.tray_planner import CellRecord


def test_tray_counts_sorts_the_records_and_rejects_a_grasp_through_the_cotyledons(
        benchmark_module):
    bench = benchmark_module("bench_picks")
    tray = grow_tray(WorldConfig(tray_type=72), 5)
    cells = [(r, c) for r in range(tray.tray.rows) for c in range(tray.tray.cols)]
    seeded = [rc for rc in cells if tray.seedling(*rc) is not None][:4]
    empty = next(rc for rc in cells if tray.seedling(*rc) is None)
    oracle = [TrayGrasp(*oracle_grasp(tray, *rc)) for rc in seeded]
    s = tray.seedling(*seeded[3])
    # Fingers closing along the cotyledons at 1 mm around the stem: through both leaves.
    through = TrayGrasp(float(s.stem_base[0]), float(s.stem_base[1]), float(s.leaf_axis), 0.001)
    records = [
        CellRecord(*seeded[0], empty=False, outcome="picked", grasp=oracle[0], tried=1),
        CellRecord(*seeded[1], empty=False, outcome="picked", grasp=oracle[1], tried=3),
        CellRecord(*seeded[2], empty=False, outcome="picked", grasp=oracle[2], tried=4,
                   refined=True),
        CellRecord(*seeded[3], empty=False, outcome="picked", grasp=through, tried=1),
        CellRecord(*seeded[3], empty=False, outcome="skipped", skip="not verified", tried=5),
        CellRecord(*empty, empty=True, outcome="empty"),
    ]
    got = bench.tray_counts(records, np.eye(4), tray)
    assert got == {"seedlings": 5, "planned": 4, "straight": 3, "first": 2, "refined": 1,
                   "skipped": 1, "tried": 9, "not clear": 1, "touching": 1}
    # The grasps are moved into the believed frame before the test: shifted 5 cm, the oracle's
    # grasp lands in the next cell's leaves or walls.
    X = np.eye(4)
    X[0, 3] = 0.05
    assert bench.tray_counts(records[:1], X, tray)["not clear"] == 1
    # The oracle's grasp slid along its closing direction in 0.05 mm steps: the first
    # position the oracle's test rejects lies within its margins, not on a leaf or the wall.
    g = oracle[0]
    step = 5e-5 * np.array([np.cos(g.phi), np.sin(g.phi)])
    slid = next(s for k in range(1, 200)
                if not grasp_clear(tray, *seeded[0], s := g._replace(x=g.x + k * step[0],
                                                                      y=g.y + k * step[1])))
    record = CellRecord(*seeded[0], empty=False, outcome="picked", grasp=slid, tried=1)
    got = bench.tray_counts([record], np.eye(4), tray)
    assert got["not clear"] == 1 and got["touching"] == 0


def test_rows_give_the_difference_from_the_first_weights(benchmark_module):
    bench = benchmark_module("bench_picks")
    one = dict(zip(bench.COUNTS, (10, 9, 6, 5, 3, 1, 12, 0, 0), strict=True))
    two = dict(zip(bench.COUNTS, (10, 10, 8, 7, 2, 0, 11, 1, 0), strict=True))
    rows = bench.rows({"a.pt": {"128/0": one}, "b.pt": {"128/0": two}})
    assert len(rows) == 2 and rows[0][1] == rows[1][1] == "128"
    assert rows[0][-2:] == ("+0", "+0")
    assert rows[1][-2:] == ("+2", "-1")
    assert rows[1][4] == "10 (100.0 %)" and rows[0][9] == "1.33"
    # Two standards: a row for each and one for both, each against the first weights.
    rows = bench.rows({"a.pt": {"128/0": one, "32/0": two}, "b.pt": {"128/0": two, "32/0": two}})
    assert [(r[1], r[2], r[3]) for r in rows] == [("128", 1, 10), ("128", 1, 10), ("32", 1, 10),
                                                 ("32", 1, 10), ("all", 2, 20), ("all", 2, 20)]
    assert [r[-2] for r in rows] == ["+0", "+2", "+0", "+0", "+0", "+2"]


def test_weights_are_keyed_by_content_and_a_bad_cache_is_refused(benchmark_module, tmp_path):
    bench = benchmark_module("bench_picks")
    a, shards = tmp_path / "a.pt", tmp_path / "shards"
    a.write_bytes(b"one")
    shards.mkdir()
    (shards / "weights-00.pt").write_bytes(b"one")
    key = bench.sha256(a)
    assert bench.sha256(shards) != key  # a folder hashes its files' names too
    (shards / "weights-01.pt").write_bytes(b"two")
    before = bench.sha256(shards)
    (shards / "weights-01.pt").write_bytes(b"three")
    assert bench.sha256(shards) != before
    bad = tmp_path / "cache.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not a cache this script wrote"):
        bench.measure([a], [128], [0], "depth", bad)
    assert bad.read_text() == "{not json"  # left as it was
