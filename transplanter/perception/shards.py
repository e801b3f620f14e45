"""A checkpoint stored as several files of bounded size (for transfers that cap a file's size).

write_shards(ckpt, folder, max_mib) writes folder/weights-00.pt, weights-01.pt, ...: each a dict
{"format": SHARD_FORMAT, "shard": i, "shards": n, "model": part of the state dict}, the first
also holding every other key of the checkpoint. join_shards(folder) puts the checkpoint together
again (torch.load with weights_only=True); detector.load_checkpoint accepts such a folder.
"""

from __future__ import annotations

from pathlib import Path

import torch

from planning.atomic import atomic_path

SHARD_FORMAT = "transplanter-lrgn-shard-1"
SHARD_GLOB = "weights-*.pt"


def _nbytes(t: torch.Tensor) -> int:
    return t.numel() * t.element_size()


def write_shards(ckpt: dict, folder: Path, max_mib: float = 15.0) -> list[Path]:
    """Split ckpt's "model" state dict into files of at most max_mib MiB of tensor data (a
    tensor larger than that gets a file of its own); returns the paths, in order."""
    limit = int(max_mib * 2**20)
    parts: list[dict] = [{}]
    size = 0
    for k, v in ckpt["model"].items():
        if parts[-1] and size + _nbytes(v) > limit:
            parts.append({})
            size = 0
        parts[-1][k] = v
        size += _nbytes(v)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rest = {k: v for k, v in ckpt.items() if k != "model"}
    paths = []
    for i, part in enumerate(parts):
        path = folder / f"weights-{i:02d}.pt"
        record = {"format": SHARD_FORMAT, "shard": i, "shards": len(parts), "model": part}
        if i == 0:
            record["checkpoint"] = rest
        with atomic_path(path) as tmp:
            torch.save(record, tmp)
        paths.append(path)
    return paths


def join_shards(folder: Path) -> dict:
    """The checkpoint whose shards lie in folder; a missing or foreign shard raises a one-line
    ValueError."""
    paths = sorted(Path(folder).glob(SHARD_GLOB))
    if not paths:
        raise ValueError(f"{folder}: no weight shards ({SHARD_GLOB})")
    records = [torch.load(p, map_location="cpu", weights_only=True) for p in paths]
    for i, (p, r) in enumerate(zip(paths, records, strict=True)):
        if not isinstance(r, dict) or r.get("format") != SHARD_FORMAT or r.get("shard") != i:
            raise ValueError(f"{p} is not shard {i} of a checkpoint written by write_shards")
    if records[0]["shards"] != len(records):
        raise ValueError(f"{folder}: {len(records)} shards of {records[0]['shards']}")
    model = {k: v for r in records for k, v in r["model"].items()}
    return {**records[0]["checkpoint"], "model": model}
