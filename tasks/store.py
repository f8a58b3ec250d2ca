"""Content-addressed stage outputs under ``<artifacts>/cache/<stage>/<key>/``.

key = hash(stage name, stage code version, the config slice the stage reads, upstream keys). An
upstream key is a digest of everything that determines the upstream output (stages are
deterministic for a given key), so keys can be computed — and staleness predicted — without
running anything. Outputs are written to a temporary sibling folder and renamed into place, so a
crash never leaves a half-written stage that looks finished.

Crash leftovers: a writer holds an exclusive `flock` on `.tmp-<key>-<host>-<pid>-<id>.lock` beside its
temporary folder for as long as it writes; the kernel drops that lock when the process dies (even
by SIGKILL), so `sweep()` can tell the folders of dead writers on this host from those of live ones
(other processes, Dask workers) and remove only the former. Other hosts' folders are left alone:
`flock` is not reliable across machines on every network file system.
"""

from __future__ import annotations

import dataclasses
import errno
import fcntl
import hashlib
import json
import os
import re
import shutil
import socket
import stat
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from singer_core.errors import SingerError, StorageError
from tasks.faults import fault_point

MARKER = "stage.json"
TMP_PREFIX = ".tmp-"
_HOST = re.sub(r"[^A-Za-z0-9]", "_", socket.gethostname())[:40] or "host"
_TMP_RE = re.compile(r"^\.tmp-(?P<key>[0-9a-f]+)-(?P<host>[A-Za-z0-9_]+)-(?P<pid>\d+)-[0-9a-f]{8}$")
# Errors that mean "the disk or folder cannot take this output" rather than a bug.
_STORAGE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.ENOTDIR, errno.EIO,
                   errno.EFBIG}


def storage_error(exc: OSError, what: str, where: Path) -> StorageError:
    """One actionable line for an OSError met while writing `what` under `where`."""
    name = errno.errorcode.get(exc.errno or 0, "error")
    hint = "free disk space (earlier outputs are intact; rerun to resume)" if exc.errno in (
        errno.ENOSPC, errno.EDQUOT, errno.EFBIG) else "set paths.artifacts to a writable folder"
    return StorageError(f"cannot write {what} under {where}: {exc.strerror or exc} ({name}); {hint}")


def to_jsonable(obj: Any) -> Any:
    """Dataclasses, dicts, lists and tuples as plain JSON-able values (what keys and records hash and store)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    return obj


def flatten(tree: Any, prefix: str = "") -> dict[str, Any]:
    """{"a": {"b": 1}, "c": {}} -> {"a.b": 1, "c": {}}: nested config as dotted keys over its leaves (an empty
    dict is a leaf). One flattener for MLflow params, Dask settings and `singer status`'s diffs."""
    tree = to_jsonable(tree)
    if not isinstance(tree, dict) or not tree:
        return {prefix[:-1]: tree} if prefix else {}
    out: dict[str, Any] = {}
    for k, v in tree.items():
        if isinstance(v, dict) and v:
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def regular_files(path: Path) -> Iterator[os.stat_result]:
    """`os.lstat` of every regular file under `path` (symbolic links are not followed: the dataset stage's staging
    links to the shards are gone by the time it publishes, and a link's target is counted where it lives)."""
    for root, _dirs, files in os.walk(path):
        for f in files:
            st = os.lstat(os.path.join(root, f))
            if stat.S_ISREG(st.st_mode):
                yield st


def disk_bytes(paths: Iterable[Path], seen: set[tuple[int, int]] | None = None) -> int:
    """Bytes on disk of the regular files under `paths`, each inode once: the dataset stage hard-links the shards'
    image and semantic files, and a per-name sum would count them once per dataset and once per shard.
    seen: (st_dev, st_ino) of files already counted elsewhere (not counted again; updated with these)."""
    seen = set() if seen is None else seen
    total = 0
    for path in paths:
        for st in regular_files(path):
            if (st.st_dev, st.st_ino) not in seen:
                seen.add((st.st_dev, st.st_ino))
                total += st.st_size
    return total


def stage_key(stage: str, version: str, config: Any, upstream: dict[str, str] | None = None) -> str:
    """The cache key of one stage instance (hex, 20 chars)."""
    blob = json.dumps(
        {"stage": stage, "version": version, "config": to_jsonable(config), "upstream": upstream or {}},
        sort_keys=True,
        separators=(",", ":"),
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def _lock_free(lock_path: Path) -> bool:
    """True if no live process holds the writer lock `lock_path` (a missing file counts as held)."""
    try:
        fd = os.open(lock_path, os.O_RDWR)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except OSError:  # BlockingIOError: a live writer holds it
        return False
    finally:
        os.close(fd)


class StageStore:
    """Where stage outputs live; ``publish`` writes one atomically."""

    def __init__(self, artifacts: str | os.PathLike) -> None:
        self.root = Path(artifacts) / "cache"

    def path(self, stage: str, key: str) -> Path:
        return self.root / stage / key

    def done(self, stage: str, key: str) -> bool:
        return (self.path(stage, key) / MARKER).is_file()

    def record(self, stage: str, key: str) -> dict:
        """The stage.json of a finished stage (its config slice, upstream keys and summary)."""
        return json.loads((self.path(stage, key) / MARKER).read_text())

    def publish(
        self,
        stage: str,
        key: str,
        write: Callable[[Path], dict],
        config: Any = None,
        upstream: dict[str, str] | None = None,
    ) -> dict:
        """Run ``write(tmp_dir) -> summary`` into a temporary folder, then rename it into place.

        Returns the stage record. If another writer finished the same key first, its output wins
        (both are identical by construction) and the temporary folder is removed.
        """
        final = self.path(stage, key)
        tmp = final.parent / f"{TMP_PREFIX}{key}-{_HOST}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        lock_path = tmp.with_name(tmp.name + ".lock")
        lock = None
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
            lock = open(lock_path, "w")  # noqa: SIM115 - held (flocked) until the output is published
            fcntl.flock(lock, fcntl.LOCK_EX)
            tmp.mkdir()
        except OSError as e:
            if lock is not None:
                lock_path.unlink(missing_ok=True)
                lock.close()
            raise storage_error(e, f"the {stage} stage", final.parent) from e
        try:
            t0 = time.perf_counter()
            summary = write(tmp) or {}
            record = {"stage": stage, "key": key, "config": to_jsonable(config), "upstream": upstream or {},
                      "summary": to_jsonable(summary), "elapsed_s": round(time.perf_counter() - t0, 3)}
            (tmp / MARKER).write_text(json.dumps(record, indent=1, sort_keys=True))
            fault_point(stage)  # test hook (tasks/faults.py): everything written, nothing published yet
            if final.exists():  # an identical output landed meanwhile (or a broken one: replace it)
                if (final / MARKER).is_file():
                    shutil.rmtree(tmp, ignore_errors=True)
                    return self.record(stage, key)
                shutil.rmtree(final)
            os.replace(tmp, final)
        except BaseException as e:
            shutil.rmtree(tmp, ignore_errors=True)
            if isinstance(e, OSError) and not isinstance(e, SingerError) and e.errno in _STORAGE_ERRNOS:
                raise storage_error(e, f"the {stage} stage", final.parent) from e
            raise
        finally:
            lock_path.unlink(missing_ok=True)
            lock.close()
        return record

    def sweep(self) -> list[Path]:
        """Remove the temporary folders that writers on this host left when they died; returns them."""
        removed: list[Path] = []
        if not self.root.is_dir():
            return removed
        for stage_dir in self.root.iterdir():
            if not stage_dir.is_dir():
                continue
            for tmp in stage_dir.glob(f"{TMP_PREFIX}*"):
                m = _TMP_RE.match(tmp.name)
                if not m or m["host"] != _HOST or not tmp.is_dir():
                    continue
                lock_path = tmp.with_name(tmp.name + ".lock")
                if _lock_free(lock_path):
                    shutil.rmtree(tmp, ignore_errors=True)
                    lock_path.unlink(missing_ok=True)
                    removed.append(tmp)
            now = time.time()
            for lock_path in stage_dir.glob(f"{TMP_PREFIX}*.lock"):  # a writer died before making its folder
                try:
                    old = now - lock_path.stat().st_mtime > 60  # not one that is about to make it
                except OSError:
                    continue
                if old and _TMP_RE.match(lock_path.stem) and not lock_path.with_suffix("").exists() \
                        and _lock_free(lock_path):
                    lock_path.unlink(missing_ok=True)
        return removed

    def temporaries(self) -> list[Path]:
        """Every temporary folder under the store (live writers' and dead ones'), for checks and tests."""
        return sorted(p for p in self.root.glob(f"*/{TMP_PREFIX}*") if p.is_dir()) if self.root.is_dir() else []
