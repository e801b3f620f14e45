"""The GPU training path, dry-run on the CPU: pack a dataset, run the device script with a tiny
budget, and load the weight shards it writes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.test_perception import write_dataset
from transplanter.perception.detector import GraspDetector, load_checkpoint
from transplanter.perception.pack import pack
from transplanter.perception.shards import join_shards, write_shards

ROOT = Path(__file__).resolve().parent.parent


def test_pack_is_a_dataset_at_the_input_size(tmp_path):
    src = write_dataset(tmp_path / "src", n_train=8, n_val=4, size=64)
    record = pack([src], tmp_path / "pack", input_size=48)
    assert record["samples"] == 12 and record["train"] == 8 and record["val"] == 4
    from transplanter.perception.data import GraspDataset

    a = GraspDataset(src, "val", 48)
    b = GraspDataset(tmp_path / "pack", "val", 48)
    for i in range(len(a)):
        x, y = a[i], b[i]
        assert torch.equal(x["region"], y["region"]) and x["empty"] == y["empty"]
        assert torch.equal(x["angle_bin"], y["angle_bin"])
        assert (x["image"].float() - y["image"].float()).abs().mean() < 4.0  # lossy WebP
    # The graded quality map travels too (float16, resized once).
    a = GraspDataset(src, "val", 48, target="quality")
    b = GraspDataset(tmp_path / "pack", "val", 48, target="quality")
    for i in range(len(a)):
        x, y = a[i], b[i]
        assert torch.allclose(x["region"], y["region"], atol=2e-3)
        assert torch.equal(x["angle_bin"], y["angle_bin"])
        assert x["empty"] or x["region"].max() > 0.5
    # The stem base travels, so --shifted-repeat finds the same shifted crops in a pack.
    a, b = GraspDataset(src, "all", 48), GraspDataset(tmp_path / "pack", "all", 48)
    assert np.allclose(a.shifts_mm(), b.shifts_mm(), atol=1e-6, equal_nan=True)
    assert np.isfinite(a.shifts_mm()).sum() == 9  # the 3 empty cells have none
    # The crops' view travels: the weights trained on a pack say what they saw.
    from transplanter.perception.data import dataset_view

    assert record["view"] == "camera" == dataset_view(tmp_path / "pack")
    (src / "dataset.json").write_text(json.dumps({"view": "top"}))
    assert pack([src], tmp_path / "top", input_size=48)["view"] == "top"
    assert dataset_view(tmp_path / "top") == "top"
    with pytest.raises(ValueError, match="not empty"):
        pack([src], tmp_path / "pack", input_size=48)
    with pytest.raises(ValueError, match="max-mib"):
        pack([src], tmp_path / "small", input_size=48, max_mib=0.001)


def test_a_pack_holds_one_label_set_and_the_size_limit_refuses_in_one_line(tmp_path, capsys):
    from tests.test_paper_labels import hand_folder
    from transplanter.perception.data import GraspDataset, has_labels

    src = hand_folder(tmp_path / "src")  # physical grasps at u = 20 px, the paper's at 44
    for labels, other in (("physical", "paper"), ("paper", "physical")):
        out = tmp_path / labels
        assert pack([src], out, input_size=32, labels=labels)["labels"] == labels
        keys = set().union(*(np.load(f).files for f in (out / "labels").glob("*.npz")))
        assert ("paper_region" in keys) == (labels == "paper")
        assert ("region" in keys) == ("quality" in keys) == (labels == "physical")
        assert has_labels(out, labels) and not has_labels(out, other)
        grasp = GraspDataset(out, "all", 32, labels=labels).decoded(0)["grasp_in"]
        assert grasp[0] == pytest.approx((20.0 if labels == "physical" else 44.0) / 2, abs=0.5)
        with pytest.raises(ValueError, match=f"{labels} labels only|no paper labels"):
            GraspDataset(out, "all", 32, labels=other).decoded(0)
    from transplanter.perception.pack import main

    assert main(["--data", str(src), "--out", str(tmp_path / "big"), "--input-size", "32",
                 "--max-mib", "0.001"]) == 2
    err = capsys.readouterr().err
    line = err.split("\r")[-1]  # after the progress bar
    assert line.startswith("pack: error: the pack would hold") and line.count("\n") == 1
    assert "max-mib 0.001" in line and "Traceback" not in err
    assert not (tmp_path / "big").exists()
    assert main(["--data", str(tmp_path / "physical"), "--out", str(tmp_path / "p2"),
                 "--labels", "paper"]) == 2
    assert "no paper labels to pack" in capsys.readouterr().err
    # The job trains on the set its pack holds; another set is refused before it trains.
    from transplanter.perception.device_job import main as job

    assert job(["--pack", str(tmp_path / "physical"), "--out", str(tmp_path / "job"),
                "--device", "cpu", "--labels", "paper"]) == 2
    assert "holds the physical labels only" in capsys.readouterr().err


def test_shards_round_trip_and_refuse_foreign_files(tmp_path):
    ckpt = {"format": "x", "epoch": 3,
            "model": {f"w{i}": torch.full((1000,), float(i)) for i in range(5)}}
    paths = write_shards(ckpt, tmp_path / "w", max_mib=0.005)  # 4000 bytes a tensor: one each
    assert len(paths) == 5 and all(p.stat().st_size < 16 * 2**20 for p in paths)
    back = join_shards(tmp_path / "w")
    assert back["epoch"] == 3 and all(torch.equal(back["model"][k], v)
                                      for k, v in ckpt["model"].items())
    paths[1].unlink()
    with pytest.raises(ValueError, match="shard"):
        join_shards(tmp_path / "w")


def test_device_script_dry_run_on_the_cpu(tmp_path):
    # 24 training crops, 18 of them seedlings whose grasp lies off the stem base (write_dataset
    # puts every stem at the tray origin), 6 empty: with SHIFTED_REPEAT 2, EMPTY_REPEAT 3 and
    # the one packed folder twice (FOLDER_REPEAT 2) an epoch holds 18 x 4 + 6 x 6 = 108 items,
    # six batches of the paper preset's 16 instead of one.
    src = write_dataset(tmp_path / "src", n_train=24, n_val=4, size=64)
    pack([src], tmp_path / "pack", input_size=48)
    out = tmp_path / "out"
    out.mkdir()
    env = {**os.environ, "OUT": str(out), "PACK": str(tmp_path / "pack"), "MINUTES": "0.02",
           "DEVICE": "cpu", "WORKERS": "0", "PYTHON": sys.executable,
           "OMP_WAIT_POLICY": "PASSIVE", "SHIFTED_REPEAT": "2", "EMPTY_REPEAT": "3",
           "FOLDER_REPEAT": "2", "TARGET": "quality"}
    run = subprocess.run(["bash", str(ROOT / "tools" / "device_train.sh")], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "epochs in" in run.stdout
    shards = sorted((out / "weights").glob("weights-*.pt"))
    assert shards and all(p.stat().st_size <= 16 * 2**20 for p in shards)
    assert len(shards) >= 2  # the full LRGN in bf16 is about 29 MB
    history = json.loads((out / "history.json").read_text())
    assert history and history[-1]["epoch"] >= 1
    recipe = json.loads((out / "train_config.json").read_text())
    assert recipe["shifted_repeat"] == 2 and recipe["folder_repeat"] == [2]
    assert recipe["empty_repeat"] == 3 and recipe["target"] == "quality"
    assert history[0]["epoch_batches"] == 6
    ckpt = load_checkpoint(out / "weights")
    assert ckpt["input_size"] == 48 and ckpt["stored_dtype"] == "bfloat16"
    det = GraspDetector(out / "weights", precision="fp32")
    crops = torch.randint(0, 255, (2, 64, 64, 3), dtype=torch.uint8).numpy()
    assert len(det.detect(crops)) == 2


def test_a_pack_keeps_its_folders_for_folder_repeat(tmp_path, capsys):
    from transplanter.cli import main as cli_main
    from transplanter.perception.data import GraspDataset, source_folders

    a = write_dataset(tmp_path / "a", n_train=8, n_val=4, size=64)
    b = write_dataset(tmp_path / "b", n_train=4, n_val=4, size=64, seed=1)
    pack([a, b], tmp_path / "pack", input_size=48)
    names = source_folders(tmp_path / "pack")
    assert [n.rsplit(":", 1)[1] for n in names] == ["a", "b"]
    assert source_folders([a, tmp_path / "pack"])[1:] == names
    ds = GraspDataset(tmp_path / "pack", "train", 48)
    assert ds.folders == 2 and np.bincount(ds.folder).tolist() == [8, 4]
    assert len(ds.epoch_pool(1, (1, 3))) == 8 + 3 * 4
    both = GraspDataset([a, tmp_path / "pack"], "train", 48)
    assert both.folders == 3 and np.bincount(both.folder).tolist() == [8, 8, 4]
    assert cli_main(["train", "--data", str(tmp_path / "pack"), "--out", str(tmp_path / "run"),
                     "--folder-repeat", "1", "2", "3"]) == 2
    assert "3 counts for 2 dataset folders" in capsys.readouterr().err
    # A pack without the manifest's source column: the folders from the tray numbers.
    manifest = tmp_path / "pack" / "manifest.csv"
    rows = [r.split(",") for r in manifest.read_text().splitlines()]
    col = rows[0].index("source")
    manifest.write_text("\n".join(",".join(r[:col] + r[col + 1:]) for r in rows) + "\n")
    assert np.bincount(GraspDataset(tmp_path / "pack", "train", 48).folder).tolist() == [8, 4]
    (tmp_path / "pack" / "pack.json").write_text(json.dumps({"sources": ["a"]}))
    with pytest.raises(ValueError, match="pack it again"):
        GraspDataset(tmp_path / "pack", "train", 48)


def test_recipe_line_names_packed_folders_or_numbers_them(tmp_path):
    from transplanter.perception.model_card import _recipe
    from transplanter.perception.train import TrainConfig

    a = write_dataset(tmp_path / "a", n_train=4, n_val=2, size=64)
    b = write_dataset(tmp_path / "b", n_train=4, n_val=2, size=64, seed=1)
    pack([a, b], tmp_path / "pack", input_size=48)
    cfg = {**TrainConfig(folder_repeat=(1, 3)).to_dict(), "loss": "-"}
    assert f"`{(tmp_path / 'pack').as_posix()}:b` x3" in _recipe(cfg, [tmp_path / "pack"])
    # The recorded pack is gone (another machine): the counts stay, numbered.
    assert "crops per epoch folder 1 x1, folder 2 x3" in _recipe(cfg, [tmp_path / "gone"])
    assert "cosine lr 0.001 to 1e-05 across the batches" in _recipe(
        {**cfg, "schedule": "cosine-batch", "lr": 1e-3, "lr_min": 1e-5}, [tmp_path / "gone"])
