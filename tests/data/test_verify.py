"""`verify_dataset`: every corrupt, missing or inconsistent piece of a dataset is found and named."""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
import zarr

from singer_core.data import DatasetError, SingerDataset, content_digest, verify_dataset
from singer_core.data.schema import array_sha256
from singer_core.data.verify import SUMS_FILE, read_sums, write_sums
from tests.data.test_zarr_dataset import build


@pytest.fixture(scope="module")
def sound(tmp_path_factory) -> Path:
    return build(tmp_path_factory.mktemp("verify"))


@pytest.fixture
def copy(sound, tmp_path) -> Path:
    return Path(shutil.copytree(sound, tmp_path / "ds.zarr"))


def test_sound_dataset_verifies_and_digest_ignores_paths_and_provenance(sound, tmp_path):
    report = verify_dataset(sound)
    assert report.ok, report.problems
    assert report.files == len(read_sums(sound)) and report.files == sum(1 for p in sound.rglob("*") if p.is_file()) - 1
    assert report.line().startswith("ok: ") and report.content_digest in report.line()
    again = build(tmp_path)  # a second, independent build of the same inputs
    assert content_digest(again) == report.content_digest
    g = zarr.open_group(str(again), mode="r+")
    g.attrs["config"] = {"paths": {"artifacts": "/elsewhere"}}  # provenance, not content
    write_sums(again)
    assert content_digest(again) == report.content_digest
    g["t"][0] = np.float32(-1.0)
    assert SingerDataset.open(again)["t"][0] == -1.0
    with pytest.raises(DatasetError, match="failed verification"):
        content_digest(again)


def test_missing_shard_file_is_named_with_its_samples(copy):
    (copy / "state" / "c" / "1" / "0").unlink()  # zarr would read these samples back as zeros
    report = verify_dataset(copy)
    assert not report.ok
    assert report.problems[0].startswith("missing file state/c/1/0 (state samples 80..159, parts 0-1)")
    assert "part 0: state[0:120] does not match its sha256 (stored in state/c/0/0, state/c/1/0)" in report.problems
    assert "part 1: state[120:200] does not match its sha256 (stored in state/c/1/0, state/c/2/0)" in report.problems


def test_corrupt_chunk_bytes_are_named(copy):
    f = copy / "image" / "c" / "0" / "0" / "0" / "0"
    raw = bytearray(f.read_bytes())
    raw[100:140] = bytes(40)
    f.write_bytes(bytes(raw))
    report = verify_dataset(copy)
    assert report.problems[0].startswith("corrupt file image/c/0/0/0/0 (image samples 0..39, part 0)")
    assert any(p.startswith("part 0: ") and "image/c/0/0/0/0" in p for p in report.problems[1:])
    assert report.content_digest is None or not report.ok


def test_values_are_checked_even_with_consistent_checksums(copy):
    """NaN written by something that also fixed the checksums: the writer's own checks still catch it."""
    g = zarr.open_group(str(copy), mode="r+")
    state = g["state"][...]
    state[5, 0] = np.nan
    g["state"][...] = state
    parts = g.attrs["parts"]
    parts[0]["sha256"]["state"] = array_sha256(state[: parts[0]["samples"]])
    g.attrs["parts"] = parts
    write_sums(copy)
    report = verify_dataset(copy)
    assert report.problems == ["part 0: state has NaN/inf (first at sample 5); fix the rollout before writing"]


def test_actions_outside_the_recorded_bounds_are_found(copy):
    g = zarr.open_group(str(copy), mode="r+")
    parts = g.attrs["parts"]
    parts[2]["action_high"] = [1.0, 8.0, 8.0, 0.5]  # tighter than what was written
    g.attrs["parts"] = parts
    write_sums(copy)
    report = verify_dataset(copy)
    assert len(report.problems) == 1 and report.problems[0].startswith("part 2: action[") and "outside" in report.problems[0]


def test_counts_and_unexpected_files(copy):
    g = zarr.open_group(str(copy), mode="r+")
    g.attrs["num_samples"] = 1
    (copy / "stray.bin").write_bytes(b"x")
    problems = verify_dataset(copy).problems
    assert "unexpected file stray.bin (not in SHA256SUMS)" in problems
    assert any(p.startswith("corrupt file zarr.json") for p in problems)
    assert any(p.startswith("num_samples attribute is 1") for p in problems)


def test_foreign_arrays_are_refused_before_decoding(copy):
    meta = json.loads((copy / "theta" / "zarr.json").read_text())
    meta["data_type"] = "float64"
    (copy / "theta" / "zarr.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="array theta is .* dtype float32; it was not written by this schema"):
        verify_dataset(copy)


def test_damaged_manifest_file(copy):
    (copy / SUMS_FILE).write_text("not a manifest\n")
    assert "line 1 is not '<sha256>  <path>'" in verify_dataset(copy).problems[0]


def test_stamp_skips_the_full_pass_only_while_no_file_changed(copy, tmp_path):
    stamp = tmp_path / "verified.json"
    first = verify_dataset(copy, stamp=stamp)
    assert first.ok and stamp.is_file()
    again = verify_dataset(copy, stamp=stamp)  # nothing changed: the recorded report, with a note saying so
    assert again.ok and again.content_digest == first.content_digest and again.files == first.files
    assert any("files unchanged" in n for n in again.notes) and not any("files unchanged" in n for n in first.notes)
    f = copy / "action" / "c" / "0" / "0"
    raw = bytearray(f.read_bytes())
    raw[len(raw) // 2] ^= 0x5A
    f.write_bytes(bytes(raw))  # a new mtime: the stamp no longer vouches for it
    bad = verify_dataset(copy, stamp=stamp)
    assert not bad.ok and bad.problems[0].startswith("corrupt file action/c/0/0")
    assert verify_dataset(copy, stamp=stamp).problems == bad.problems  # a failed pass never stamps


def test_stamp_rehashes_files_whose_mtime_cannot_tell(copy, tmp_path):
    """A file written within the clock's granularity of the pass ("racy", as git calls it): corrupting it and
    putting its size and mtime back is still caught, because the stamp holds its sha256."""
    stamp = tmp_path / "verified.json"
    f = copy / "state" / "c" / "0" / "0"
    now = time.time_ns()
    os.utime(f, ns=(now, now))  # as if written just before the pass
    assert verify_dataset(copy, stamp=stamp).ok
    assert "state/c/0/0" in json.loads(stamp.read_text())["racy"]
    st = f.stat()
    raw = bytearray(f.read_bytes())
    raw[len(raw) // 2] ^= 0x5A
    f.write_bytes(bytes(raw))
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert not verify_dataset(copy, stamp=stamp).ok


def test_unreadable_or_foreign_stamp_means_the_full_pass(copy, tmp_path):
    stamp = tmp_path / "verified.json"
    stamp.write_text("{not json")
    report = verify_dataset(copy, stamp=stamp)
    assert report.ok and not any("files unchanged" in n for n in report.notes)
    assert json.loads(stamp.read_text())["format"] == "singer-verified-1"  # replaced by a sound one
