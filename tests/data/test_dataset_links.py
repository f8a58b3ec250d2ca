"""The dataset hard-links its parts' image and semantic files: the same data as the parts, one copy on disk, a byte
copy where linking fails, decode + write for parts of the older (sharded) layout, and never a link to bytes that do
not match the part's sha256."""

from __future__ import annotations

import dataclasses
import errno
import os
from pathlib import Path

import numpy as np
import pytest
import zarr

from singer_core.data import ARRAY_NAMES, DatasetError, ShardWriter, SingerDataset, finalize_dataset, verify_dataset
from singer_core.data import writer as writer_mod
from singer_core.data.schema import ARRAYS, SPECS
from tests.data.test_zarr_dataset import (
    CONFIG,
    HIGH,
    LOW,
    PARAMS,
    QUERIES,
    SCENES,
    SHARD_WINDOWS,
    STEPS,
    file_bytes,
    make_batch,
    write_shard,
)

HEAVY = tuple(a.name for a in ARRAYS if a.window_files)


def parts_of(staging: Path) -> list[Path]:
    return [staging / f"part-{i:06d}" for i in range(len(SHARD_WINDOWS))]


def chunk_files(arr: zarr.Array, root: Path, windows: range) -> list[Path]:
    """Chunk file paths of `windows` (along time) of `arr`, named by zarr's own chunk key encoding."""
    tail = (0,) * (arr.ndim - 1)
    return [root / arr.path / arr.metadata.encode_chunk_key((k, *tail)) for k in windows]


def unique_bytes(*roots: Path) -> int:
    seen: dict[tuple[int, int], int] = {}
    for root in roots:
        for p in root.rglob("*"):
            if p.is_file() and not p.is_symlink():
                st = p.stat()
                seen[(st.st_dev, st.st_ino)] = st.st_size
    return sum(seen.values())


def heavy_files(root: Path) -> list[Path]:
    return [p for name in HEAVY for p in (root / name / "c").rglob("*") if p.is_file()]


def write_parts(staging: Path, zero_window: bool = False) -> None:
    for i, n in enumerate(SHARD_WINDOWS):
        batch = make_batch(i, n)
        if zero_window and i == 1:
            batch["semantic"][STEPS:2 * STEPS] = 0.0  # an all-fill window: zarr writes no file for it
        ShardWriter(staging, PARAMS, LOW, HIGH).write(i, batch, SCENES, QUERIES)


def assert_equals_parts(ds_path: Path, staging: Path) -> None:
    """Array by array, the dataset's samples of each part equal that part's (both read through zarr)."""
    ds = SingerDataset.open(ds_path)
    for entry, part in zip(ds.attrs["parts"], parts_of(staging)):
        g = zarr.open_group(str(part), mode="r")
        a, b = entry["start"], entry["start"] + entry["samples"]
        for k in ARRAY_NAMES:
            np.testing.assert_array_equal(ds[k][a:b], g[k][...], err_msg=f"{k} of {part.name}")
    report = verify_dataset(ds_path)
    assert report.ok, report.problems


def test_heavy_arrays_are_the_parts_files_hard_linked(tmp_path):
    staging = tmp_path / "staging"
    write_parts(staging, zero_window=True)
    out = finalize_dataset(staging, tmp_path / "ds.zarr", PARAMS, CONFIG, expected_parts=3)
    assert_equals_parts(out, staging)
    root = zarr.open_group(str(out), mode="r")
    assert root["semantic"][SHARD_WINDOWS[0] * STEPS + STEPS:][:STEPS].max() == 0

    first = 0
    for part, windows in zip(parts_of(staging), SHARD_WINDOWS):
        g = zarr.open_group(str(part), mode="r")
        for k in HEAVY:
            assert g[k].shards is None and g[k].chunks[0] == STEPS  # one window per file in the part too
            src = chunk_files(g[k], part, range(windows))
            dst = chunk_files(root[k], out, range(first, first + windows))
            for s, d in zip(src, dst):
                assert s.is_file() == d.is_file()  # the all-fill window: absent in both
                if s.is_file():
                    assert os.stat(s).st_ino == os.stat(d).st_ino and os.stat(d).st_nlink == 2
        first += windows
    assert not (out / "semantic" / "c" / str(SHARD_WINDOWS[0] + 1)).exists()
    assert not chunk_files(root["semantic"], out, range(SHARD_WINDOWS[0] + 1, SHARD_WINDOWS[0] + 2))[0].exists()

    # On disk the heavy bytes are held once: parts + dataset is one copy of them plus the dataset's light arrays.
    heavy = sum(p.stat().st_size for p in heavy_files(out))
    light = sum(p.stat().st_size for p in out.rglob("*") if p.is_file()) - heavy
    assert heavy > 10 * light
    assert unique_bytes(staging, out) == unique_bytes(staging) + light

    # A second dataset of the same parts (a DAgger aggregate; the dataset stage stages the parts as symlinks).
    staging2 = tmp_path / "staging2"
    staging2.mkdir()
    for part in parts_of(staging):
        (staging2 / part.name).symlink_to(part, target_is_directory=True)
    again = finalize_dataset(staging2, tmp_path / "agg.zarr", PARAMS, CONFIG, expected_parts=3)
    assert file_bytes(again) == file_bytes(out)
    assert unique_bytes(staging, out, again) == unique_bytes(staging) + 2 * light


def test_link_failure_falls_back_to_a_byte_copy(tmp_path, monkeypatch):
    staging = tmp_path / "staging"
    write_parts(staging)
    linked = finalize_dataset(staging, tmp_path / "linked.zarr", PARAMS, CONFIG, expected_parts=3)
    real, tried = os.link, []

    def no_link(src, dst, *a, **k):
        if str(src).endswith(".partial"):  # zarr's own exclusive create (zarr.json in mode "w-") links a temp file
            return real(src, dst, *a, **k)
        tried.append(src)
        raise OSError(errno.EXDEV, "Invalid cross-device link")

    monkeypatch.setattr(writer_mod.os, "link", no_link)
    copied = finalize_dataset(staging, tmp_path / "copied.zarr", PARAMS, CONFIG, expected_parts=3)
    monkeypatch.undo()
    assert len(tried) == len(heavy_files(copied)) > 0
    assert file_bytes(copied) == file_bytes(linked)
    assert all(p.stat().st_nlink == 1 for p in heavy_files(copied))
    assert_equals_parts(copied, staging)


def test_old_layout_part_is_decoded_and_written(tmp_path, monkeypatch):
    """A part written before window files (image and semantic in shard_windows-long shards) is still assembled."""
    new = tmp_path / "new"
    write_parts(new)
    reference = finalize_dataset(new, tmp_path / "ref.zarr", PARAMS, CONFIG, expected_parts=3)

    staging = tmp_path / "mixed"
    write_shard(str(staging), 0)
    old_arrays = tuple(dataclasses.replace(a, window_files=False) for a in ARRAYS)
    monkeypatch.setattr(writer_mod, "ARRAYS", old_arrays)
    write_shard(str(staging), 1)
    monkeypatch.undo()
    write_shard(str(staging), 2)
    old = zarr.open_group(str(staging / "part-000001"), mode="r")
    assert old["image"].shards == (PARAMS.shard_samples, *old["image"].shape[1:])  # really the old layout

    out = finalize_dataset(staging, tmp_path / "ds.zarr", PARAMS, CONFIG, expected_parts=3)
    assert_equals_parts(out, staging)
    assert file_bytes(out) == file_bytes(reference)  # the same files as if every part were new
    root = zarr.open_group(str(out), mode="r")
    a = SHARD_WINDOWS[0]
    for k in HEAVY:
        files = chunk_files(root[k], out, range(sum(SHARD_WINDOWS)))
        links = [f.stat().st_nlink for f in files]
        assert links[:a] == [2] * a and links[a + SHARD_WINDOWS[1]:] == [2] * SHARD_WINDOWS[2]
        assert links[a:a + SHARD_WINDOWS[1]] == [1] * SHARD_WINDOWS[1]  # decoded and written, not linked


@pytest.mark.parametrize("damage", ["swap", "garbage"])
def test_a_corrupt_part_chunk_is_refused_not_linked(tmp_path, monkeypatch, damage):
    staging = tmp_path / "staging"
    write_parts(staging)
    part = staging / "part-000001"
    g = zarr.open_group(str(part), mode="r")
    f0, f1 = chunk_files(g["image"], part, range(2))
    if damage == "swap":  # a valid chunk in the wrong place: decodes, but to other pixels
        f1.write_bytes(f0.read_bytes())
    else:
        raw = bytearray(f1.read_bytes())
        raw[64:] = bytes(len(raw) - 64)
        f1.write_bytes(bytes(raw))
    real, linked = os.link, []

    def spy(src, dst, *a, **k):
        if not str(src).endswith(".partial"):  # zarr's own exclusive creates link a temp file
            linked.append(Path(src))
        return real(src, dst, *a, **k)

    monkeypatch.setattr(writer_mod.os, "link", spy)
    with pytest.raises(DatasetError, match=r"part 1/image: (bytes do not match the recorded sha256|cannot decode)"):
        finalize_dataset(staging, tmp_path / "ds.zarr", PARAMS, CONFIG, expected_parts=3)
    assert any(staging / "part-000000" in p.parents for p in linked)  # part 0's image files were linked...
    assert not any(part in p.parents for p in linked)  # ... none of part 1's
    assert sorted(p.name for p in tmp_path.iterdir()) == ["staging"]  # no dataset, no temporary folder
    assert all(p.stat().st_nlink == 1 for p in part.rglob("*") if p.is_file())


def test_window_files_is_declared_in_the_schema():
    assert HEAVY == ("image", "semantic")
    assert not any(SPECS[k].window_files for k in ARRAY_NAMES if k not in HEAVY)
