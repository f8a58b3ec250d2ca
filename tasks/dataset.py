"""The dataset stage: the shards, in plan order, assembled into one Zarr v3 group with its manifest.

The heavy arrays' chunk files (image, semantic: one window per file) are hard links to the shard stages' part files
(`finalize_dataset`), so the shards and every dataset built from them (the behaviour-cloning one, each DAgger
aggregate) hold those bytes once on disk; the light arrays are copied into the dataset's own shards.
"""

from __future__ import annotations

from pathlib import Path

from singer_core.data import DatasetParams, SingerDataset, finalize_dataset
from singer_core.errors import SingerError
from tasks.stage import Node, Stage, StageContext, node


def shard_role(i: int) -> str:
    return f"shard{i:05d}"


def _dataset_body(ctx: StageContext, n: Node, tmp: Path) -> dict:
    staging = tmp / "staging"
    staging.mkdir()
    parts, used = 0, []
    for role in sorted(n.upstream):  # shard00000, shard00001, ...: the plan's deterministic order
        part = ctx.input(n, role) / "staging" / "part-000000"
        if part.is_dir():
            (staging / f"part-{parts:06d}").symlink_to(part.resolve(), target_is_directory=True)
            parts += 1
            used.append(n.upstream[role])
    if parts == 0:
        raise SingerError("no expert rollout survived (all were discarded); see the rollout stats in `singer status`")
    out = finalize_dataset(staging, tmp / "dataset.zarr", n.inputs["dataset"], config=ctx.resolved, expected_parts=parts)
    for link in staging.iterdir():
        link.unlink()
    staging.rmdir()
    ds = SingerDataset.open(out)
    return {"samples": ds.num_samples, "windows": ds.num_windows, "shards": parts, "part_shards": used}


DATASET = Stage("dataset", "dataset manifest", "4", "dataset", "dataset", {"shard*": "shard"}, _dataset_body)
# dataset 2: SHA256SUMS of every file, per-part action bounds in the manifest
# dataset 3: schema 2 (the source array); images stored without Blosc's bitshuffle (a third fewer bytes)
# dataset 4: image and semantic one window per file, hard links to the shards' files (one copy on disk, not two)


def dataset_node(shards: list[Node], dataset: DatasetParams) -> Node:
    return node(DATASET, {"dataset": dataset}, "dataset", **{shard_role(i): s for i, s in enumerate(shards)})


def dataset_path(ctx: StageContext, n: Node) -> Path:
    return ctx.store.path(DATASET.name, n.key) / "dataset.zarr"
