"""The stage store's crash hygiene: dead writers' temporary folders are swept, live ones kept; a full disk is one
actionable error with nothing left behind; the SINGER_FAULT_AT hook fires exactly where and when it is told."""

from __future__ import annotations

import errno
import os
import threading
from pathlib import Path

import pytest

from singer_core.errors import StorageError
from tasks import faults
from tasks.store import _HOST, StageStore


def test_sweep_removes_dead_writers_and_keeps_live_ones(tmp_path):
    store = StageStore(tmp_path)
    started, release = threading.Event(), threading.Event()

    def slow_write(tmp: Path) -> dict:
        (tmp / "part.bin").write_bytes(b"x" * 10)
        started.set()
        release.wait(10)
        return {"ok": True}

    live = threading.Thread(target=store.publish, args=("shard", "a" * 20, slow_write))
    live.start()
    started.wait(10)
    stage_dir = store.root / "shard"
    dead = stage_dir / f".tmp-{'b' * 20}-{_HOST}-999999-0123abcd"  # a writer that was killed: folder + unlocked lock
    dead.mkdir()
    (dead / "half.bin").write_bytes(b"y")
    dead.with_name(dead.name + ".lock").write_text("")
    other_host = stage_dir / f".tmp-{'c' * 20}-otherhost-1-0123abcd"  # another machine's: never touched
    other_host.mkdir()
    removed = store.sweep()
    assert removed == [dead] and not dead.exists() and not dead.with_name(dead.name + ".lock").exists()
    assert other_host.exists() and len(store.temporaries()) == 2  # the live writer's folder and the other host's
    release.set()
    live.join(10)
    assert store.done("shard", "a" * 20) and store.temporaries() == [other_host]
    assert not list(stage_dir.glob("*.lock"))


def test_full_disk_is_one_line_and_leaves_nothing(tmp_path):
    store = StageStore(tmp_path)

    def fill(tmp: Path) -> dict:
        (tmp / "big.bin").write_bytes(b"z" * 100)
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(StorageError) as err:
        store.publish("rollouts", "d" * 20, fill)
    msg = str(err.value)
    assert msg.startswith(f"cannot write the rollouts stage under {store.root / 'rollouts'}: No space left on device")
    assert "(ENOSPC); free disk space (earlier outputs are intact; rerun to resume)" in msg and "\n" not in msg
    assert not store.temporaries() and not list((store.root / "rollouts").iterdir())


def test_unwritable_store_is_one_line(tmp_path):
    (tmp_path / "cache").write_text("a file where the cache folder should be")
    with pytest.raises(StorageError, match=r"cannot write the scene stage under .*set paths.artifacts to a writable"):
        StageStore(tmp_path).publish("scene", "e" * 20, lambda tmp: {})


def test_fault_hook_fires_on_the_nth_visit(monkeypatch, tmp_path):
    monkeypatch.setattr(faults, "_counts", {})
    monkeypatch.setenv(faults.ENV, "shard#2:enospc,dataset:error")
    faults.fault_point("shard")  # first visit: nothing
    with pytest.raises(OSError) as err:
        faults.fault_point("shard")
    assert err.value.errno == errno.ENOSPC
    faults.fault_point("shard")  # third visit: nothing
    with pytest.raises(RuntimeError, match="fault injected by SINGER_FAULT_AT at dataset"):
        StageStore(tmp_path).publish("dataset", "f" * 20, lambda tmp: {})
    assert not StageStore(tmp_path).temporaries()
    monkeypatch.setenv(faults.ENV, "shard#x")
    with pytest.raises(ValueError, match="must be point"):
        faults.fault_point("shard")


def test_fault_hook_is_off_by_default(monkeypatch, tmp_path):
    monkeypatch.delenv(faults.ENV, raising=False)
    assert StageStore(tmp_path).publish("tree", "0" * 20, lambda tmp: {"n": 1})["summary"] == {"n": 1}
    assert os.environ.get(faults.ENV) is None


def test_cache_bytes_count_each_hard_linked_file_once(tmp_path):
    """The datasets hard-link the shards' image files: the cache's size, and what gc frees, count each inode once."""
    from benchmarks.bench_factory import cache_sizes
    from flows.gc import freed_bytes
    from tasks.store import disk_bytes

    cache = tmp_path / "cache"
    shard, bc, agg = cache / "shard" / "k1", cache / "dataset" / "k2", cache / "dataset" / "k3"
    for d in (shard, bc, agg):
        d.mkdir(parents=True)
        (d / "own.bin").write_bytes(b"m" * 100)  # each output's own metadata
    (shard / "image.bin").write_bytes(b"x" * 10_000)
    os.link(shard / "image.bin", bc / "image.bin")
    os.link(shard / "image.bin", agg / "image.bin")
    (bc / "to-shard").symlink_to(shard, target_is_directory=True)  # not followed
    assert disk_bytes([cache]) == 10_000 + 3 * 100
    assert disk_bytes([bc]) == disk_bytes([agg]) == 10_100
    c = cache_sizes(cache, bc, samples=10)
    assert c["cache_bytes"] == 10_300 and c["dataset_bytes"] == 10_100 and c["stage_bytes"] == {
        "dataset": 10_200, "shard": 10_100}
    assert c["shared_bytes"] == 10_000 and c["cache_over_dataset"] == pytest.approx(10_300 / 10_100)
    # Removing one dataset frees only its own file while the shard and the other dataset keep the image.
    assert freed_bytes({"dataset": [bc]}) == {"dataset": 100}
    assert freed_bytes({"dataset": [bc, agg]}) == {"dataset": 200}
    assert freed_bytes({"dataset": [bc, agg], "shard": [shard]}) == {"dataset": 10_200, "shard": 100}
