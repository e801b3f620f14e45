"""`transplanter reproduce`: a paper table on a tiny budget writes a row for every arm beside
the paper's figures; a rerun skips the finished arms and resumes an unscored one from its
checkpoint without training it again; the ranking sentence says where our order departs."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from test_perception import write_dataset

from transplanter import paper_tables, tuning
from transplanter.cli import main
from transplanter.paper_tables import (
    TABLES,
    arm_folder,
    ranking_sentence,
    standard_error,
)
from transplanter.perception.pack import pack
from transplanter.perception.train import TrainConfig

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("reproduce")
    return (write_dataset(root / "train", n_train=8, n_val=4, size=64),
            write_dataset(root / "test", n_train=0, n_val=8, size=64, seed=1))


def argv(data, test, out, minutes="0.001", repeats="1", table="3"):
    return ["reproduce", "--table", table, "--data", str(data), "--test", str(test), "--out",
            str(out), "--minutes", minutes, "--labels", "physical", "--preset", "paper",
            "--input-size", "48", "--batch-size", "4", "--speed-repeats", repeats,
            "--no-progress"]


def test_the_table_has_every_arm_and_a_rerun_skips_or_resumes_them(folders, tmp_path, capsys):
    data, test = folders
    out = tmp_path / "out"
    assert main(argv(data, test, out)) == 0
    printed = capsys.readouterr().out
    text = (out / "table3.md").read_text()
    assert text in printed
    rows = {line.split(" | ")[0].lstrip("| "): line.split(" | ")
            for line in text.splitlines() if line.startswith("| ") and "---" not in line}
    assert set(rows) == {"arm"} | {a.name for a in TABLES[3].arms}
    assert rows["LRGN"][2] == "12.67" and rows["LRGN"][9] == "98.83"  # the paper's, beside ours
    assert rows["GG-CNN2"][2] == rows["GG-CNN2"][9] == "n/a"  # not known: never guessed
    for arm in TABLES[3].arms:
        cells = rows[arm.name]
        assert float(cells[1]) > 0 and float(cells[4]) > 0  # parameters, FLOPs at the input
        assert float(cells[6]) > 0 and float(cells[7]) > 0  # images/s at batch 1 and 16
        assert " ± " in cells[8]
    assert "ranks first here" in text
    results = {a.name: arm_folder(out, a) / "result.json" for a in TABLES[3].arms}
    stamps = {k: p.stat().st_mtime_ns for k, p in results.items()}

    # A rerun finds every arm finished: nothing is trained, scored or timed again.
    assert main(argv(data, test, out)) == 0
    assert "3 arms finished before, 0 to train" in capsys.readouterr().out
    assert {k: p.stat().st_mtime_ns for k, p in results.items()} == stamps

    # An arm trained but not scored (stopped before its result) resumes from its checkpoint:
    # its budget is spent, so it is scored without a batch more.
    ckpt = arm_folder(out, TABLES[3].arms[1]) / "run" / "checkpoint.pt"
    before = torch.load(ckpt, weights_only=True)
    results["GR-ConvNet"].unlink()
    assert main(argv(data, test, out)) == 0
    assert "2 arms finished before, 1 to train" in capsys.readouterr().out
    after = torch.load(ckpt, weights_only=True)
    assert after["history"] == before["history"]
    assert all(torch.equal(v, after["model"][k]) for k, v in before["model"].items())
    assert results["GR-ConvNet"].is_file()
    assert (out / "table3.md").read_text().count("| GR-ConvNet |") == 1

    # Table 6 in the same folder trains its three attention arms and shares LRGN's.
    assert main(argv(data, test, out, table="6")) == 0
    assert "1 arms finished before, 3 to train" in capsys.readouterr().out
    assert results["LRGN"].stat().st_mtime_ns == stamps["LRGN"]
    six = (out / "table6.md").read_text()
    lrgn = next(line for line in text.splitlines() if line.startswith("| LRGN |"))
    assert lrgn.replace("| LRGN |", "| MAM (LRGN) |") in six

    # Another budget in the same folder is refused in one line, naming what changed.
    assert main(argv(data, test, out, minutes="0.002")) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "minutes" in err and "--force" in err


def test_every_arm_is_a_variant_train_takes():
    for table in TABLES.values():
        assert any(a.name == table.proposed for a in table.arms)
        for arm in table.arms:
            TrainConfig(variant=arm.variant)
    variants = [a.variant for a in TABLES[5].arms]
    assert variants == ["baseline", "+drm", "+pag", "+dgfm", "+mam"]
    assert [a.variant for a in TABLES[6].arms] == ["ema", "cbam", "eca", "lrgn"]
    # Two arms share a folder (one training) exactly where their variants build one network.
    from transplanter.perception.detector import BASELINES
    from transplanter.perception.lrgn import LRGNConfig

    def network(variant):
        return variant if variant in BASELINES else LRGNConfig.named(variant)

    arms = [a for t in TABLES.values() for a in t.arms]
    for a in arms:
        for b in arms:
            assert (arm_folder("o", a) == arm_folder("o", b)) == (
                network(a.variant) == network(b.variant)), (a.variant, b.variant)


def _result(p: float, n: int) -> dict:
    return {"evaluation": {"counts": {"seedlings": n}, "accuracy_region": {"0.25": p}}}


def test_the_ranking_sentence_names_a_departure_and_its_noise():
    spec = TABLES[6]
    accuracy = {"EMA": 0.90, "CBAM": 0.80, "ECA": 0.70, "MAM (LRGN)": 0.80}
    results = {name: _result(p, 400) for name, p in accuracy.items()}
    text = ranking_sentence(spec, results)
    se = math.hypot(standard_error(0.9, 400), standard_error(0.8, 400))
    assert text.startswith("Unlike the paper, which proposes MAM (LRGN) as the best, EMA ranks")
    assert f"10.00 points ahead of MAM (LRGN) (± {100 * se:.2f}" in text
    assert "within noise" not in text  # 0.10 / 0.0250 = 4 standard errors
    # Level with the next arm, the paper's arm keeps first place; a small lead is noise.
    results["EMA"] = _result(0.80, 400)
    assert "MAM (LRGN) ranks first here, level with" in ranking_sentence(spec, results)
    results["MAM (LRGN)"] = _result(0.81, 400)
    assert "within noise" in ranking_sentence(spec, results)


def test_the_executors_are_the_tuning_ones():
    assert paper_tables.EXECUTORS == tuning.EXECUTORS


def test_the_device_script_regenerates_a_table_from_packed_folders(folders, tmp_path):
    _, test = folders
    data = write_dataset(tmp_path / "data", n_train=16, n_val=4, size=64)  # a batch of 16
    pack([data], tmp_path / "train", input_size=48, progress=False)
    pack([test], tmp_path / "test", input_size=48, progress=False)
    out = tmp_path / "out"
    out.mkdir()
    env = {**os.environ, "OUT": str(out), "TABLE": "3", "PACK": str(tmp_path / "train"),
           "TEST": str(tmp_path / "test"), "MINUTES": "0.001", "DEVICE": "cpu",
           "PRESET": "paper", "INPUT_SIZE": "48", "LABELS": "physical",
           "PYTHON": sys.executable, "OMP_WAIT_POLICY": "PASSIVE", "OMP_NUM_THREADS": "1"}
    run = subprocess.run(["bash", str(ROOT / "tools" / "device_train.sh")], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    text = (out / "table3" / "table3.md").read_text()
    assert all(f"| {a.name} |" in text for a in TABLES[3].arms)
