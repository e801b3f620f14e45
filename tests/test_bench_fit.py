"""benchmarks/bench_fit.py: the small folder of a few trays, and the arms' recipes."""

from __future__ import annotations

import csv
from dataclasses import replace

import pytest

FIELDS = ("sample_id", "tray", "row", "col", "empty", "split", "image", "label")


@pytest.fixture
def bench(benchmark_module):
    return benchmark_module("bench_fit")


@pytest.fixture
def folder(tmp_path):
    """A dataset folder's manifest of 4 trays of 2 cells (all 'train'), and its subfolders."""
    data = tmp_path / "train-128-top"
    for name in ("images", "labels", "trays"):
        (data / name).mkdir(parents=True)
    (data / "dataset.json").write_text("{}")
    with open(data / "manifest.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(FIELDS)
        for tray in range(4):
            for col in range(2):
                sid = f"t{tray:04d}_r00c{col:02d}"
                w.writerow((sid, tray, 0, col, 0, "train", f"images/{sid}.png",
                            f"labels/{sid}.npz"))
    return data


def _splits(subset):
    with open(subset / "manifest.csv", newline="") as f:
        return {(int(r["tray"]), int(r["col"])): r["split"] for r in csv.DictReader(f)}


def test_subset_holds_the_chosen_trays_split_train_and_val(bench, folder, tmp_path):
    subset = tmp_path / "fit"
    bench.make_subset(folder, [0, 2], 3, subset)
    assert _splits(subset) == {(0, 0): "train", (0, 1): "train", (2, 0): "train",
                               (2, 1): "train", (3, 0): "val", (3, 1): "val"}
    for name in ("images", "labels", "trays", "dataset.json"):
        assert (subset / name).is_symlink() and (subset / name).resolve() == folder / name
    bench.make_subset(folder, [0, 2], 3, subset)  # the same subset again: kept
    with pytest.raises(ValueError, match="is not this subset"):
        bench.make_subset(folder, [0, 1], 3, subset)
    assert _splits(subset)[(2, 0)] == "train"  # the refused call changed nothing


def test_subset_names_a_missing_tray(bench, folder, tmp_path):
    with pytest.raises(ValueError, match="no tray 7 .*trays 0-3"):
        bench.make_subset(folder, [0, 7], 3, tmp_path / "fit")
    assert not (tmp_path / "fit").exists()


def test_arms_change_one_thing_each(bench):
    recipe = bench.arm_config("recipe", "w.pt", 40)
    unfrozen = bench.arm_config("unfrozen", "w.pt", 40)
    noaug = bench.arm_config("noaug", "w.pt", 40)
    assert bench.arm_config("init", "w.pt", 40) is None
    assert (recipe.freeze, recipe.target, recipe.batch_size, recipe.input_size) == (
        "s8", "quality", 32, 128)
    assert recipe.val_every == recipe.epochs == 40 and recipe.init == "w.pt"
    assert unfrozen.freeze == "" and unfrozen.augment == recipe.augment
    assert noaug.freeze == "" and noaug.lr == unfrozen.lr
    assert noaug.augment.rotation_deg == 0.0 and noaug.augment.hflip == 0.0
    assert recipe.augment.rotation_deg > 0.0
    exact = bench.arm_config("exact", "w.pt", 40)
    fast = bench.arm_config("exact-lr2e-3", "w.pt", 40)
    assert fast.lr == 4 * exact.lr and fast.augment == exact.augment != recipe.augment
    softmax = bench.arm_config("softmax", "w.pt", 40)
    assert softmax.loss.region_softmax == 1.0 and recipe.loss.region_softmax == 0.0
    assert replace(softmax, loss=recipe.loss) == recipe
    led = bench.arm_config("region-led", "w.pt", 40)
    assert (led.loss.angle, led.loss.width) == (recipe.loss.angle / 1000,
                                                recipe.loss.width / 1000)
    assert replace(led, loss=recipe.loss) == recipe
    peak = bench.arm_config("peak", "w.pt", 40)
    assert peak.target == "peak" and replace(peak, target=recipe.target) == recipe


def test_bad_arguments_give_one_line(bench, folder, capsys):
    assert bench.main(["--data", str(folder), "--arms", "wider"]) == 2
    assert "unknown arm 'wider'" in capsys.readouterr().err
    assert bench.main(["--data", str(folder), "--init", "nowhere.pt"]) == 2
    assert "--init nowhere.pt is not a file" in capsys.readouterr().err


def test_window_reaches_the_trained_arms_only(bench, folder, capsys):
    assert bench.arm_config("exact", "w.pt", 40, 0.7).window == 0.7
    assert bench.arm_config("init", "w.pt", 40, 0.7) is None
    assert bench.main(["--data", str(folder), "--init", __file__, "--window", "0"]) == 2
    assert "window must be in (0, 1]" in capsys.readouterr().err
