"""Check a finalized dataset against everything recorded when it was written, and name what is wrong.

Three layers, cheapest first, all of them run (so one report names every corrupt or missing file):

1. files: `SHA256SUMS` in the dataset folder (written by `finalize_dataset`, `sha256sum -c` format)
   lists every file with its sha256; a missing, changed or unexpected file is named with the array,
   samples and parts it holds. A missing Zarr shard would otherwise read back as zeros, silently.
2. counts and layout: `num_samples`, `num_windows`, `meta/chunk_ends`, every array's length, dtype and
   per-sample shape, and the manifest's parts (contiguous, summing to the total).
3. values, part by part: the decoded bytes of every array against the manifest's sha256 (this also
   catches corruption that still decompresses), then the writer's own checks again (`validate_batch`:
   NaN/inf, unit quaternions, θ > 0, one rollout per window, increasing time, actions inside the bounds
   the part was written with).

`content_digest` (in the report) is a sha256 of the schema version, layout, id tables and the bytes
of every array: two datasets with the same digest hold the same samples bit for bit, whatever their
paths, provenance attributes (config, versions, git revision) or compression.

A stamp (`verify_dataset(path, stamp=...)`, what the training stages pass) saves repeating the full pass
on a dataset nothing touched: after a sound verification it records every file's size and mtime, and a
later call whose files all still match returns the recorded report (as git's index and DVC's state do)
instead of decoding ~50 s of a 120k-sample dataset again. A file modified so soon after the pass began
that its mtime could not tell (the kernel's coarse clock) is "racy": the stamp keeps its sha256 and the
check re-hashes it. Any other difference, or no stamp, means the full pass. `singer verify` always runs it.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from singer_core.data.reader import SingerDataset
from singer_core.data.schema import ARRAY_NAMES, SCHEMA_VERSION, DatasetError, array_sha256, validate_batch

SUMS_FILE = "SHA256SUMS"
_BLOCK = 1 << 20
STAMP_FORMAT = "singer-verified-1"
RACY_NS = 2_000_000_000  # files modified this close before the pass began are re-hashed when a stamp is checked


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(_BLOCK):
            h.update(block)
    return h.hexdigest()


def write_sums(folder: Path) -> Path:
    """Write `folder/SHA256SUMS` covering every other file below `folder` (sorted, POSIX paths)."""
    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.name != SUMS_FILE)
    lines = [f"{file_sha256(p)}  {p.relative_to(folder).as_posix()}\n" for p in files]
    out = folder / SUMS_FILE
    out.write_text("".join(lines))
    return out


def read_sums(folder: Path) -> dict[str, str] | None:
    """relative path -> sha256 from `folder/SHA256SUMS`, or None when the file is absent."""
    f = folder / SUMS_FILE
    if not f.is_file():
        return None
    out = {}
    for i, line in enumerate(f.read_text().splitlines(), start=1):
        digest, sep, rel = line.partition("  ")
        if not sep or len(digest) != 64 or not rel:
            raise DatasetError(f"{f}: line {i} is not '<sha256>  <path>'; the manifest is damaged, regenerate the dataset")
        out[rel] = digest
    return out


@dataclass
class VerifyReport:
    """What `verify_dataset` found. `problems` is empty for a sound dataset."""

    path: Path
    samples: int = 0
    windows: int = 0
    parts: int = 0
    files: int = 0
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    content_digest: str | None = None

    @property
    def ok(self) -> bool:
        return not self.problems

    def line(self) -> str:
        """One line: the verdict, the first problem and how many more."""
        if self.ok:
            extra = f"; {'; '.join(self.notes)}" if self.notes else ""
            files = f"{self.files} files match {SUMS_FILE}" if self.files else "no file checksums"
            return (f"ok: {self.path}: {self.samples} samples in {self.windows} windows, {self.parts} parts, "
                    f"{files}, schema v{SCHEMA_VERSION}, digest {self.content_digest}{extra}")
        more = f" (+{len(self.problems) - 1} more: {'; '.join(self.problems[1:4])}{' ...' if len(self.problems) > 4 else ''})" \
            if len(self.problems) > 1 else ""
        return f"dataset {self.path} failed verification: {self.problems[0]}{more}"

    def to_dict(self) -> dict:
        return {"path": str(self.path), "ok": self.ok, "samples": self.samples, "windows": self.windows,
                "parts": self.parts, "files": self.files, "problems": self.problems, "notes": self.notes,
                "content_digest": self.content_digest}


def _file_samples(ds: SingerDataset, name: str) -> int:
    """Samples per file of array `name`: a shard, or one window for the arrays stored a window per file."""
    arr = ds.arrays[name]
    return int((arr.shards or arr.chunks)[0])


def _holder(rel: str, ds: SingerDataset) -> str:
    """What a file holds, e.g. 'state samples 0..79, parts 0-1' for state/c/0/0."""
    name, sep, coords = rel.partition("/c/")
    if not sep or name not in ds.arrays:
        return "metadata" if rel.endswith("zarr.json") else "chunk_ends" if name == "meta/chunk_ends" else "unknown"
    try:
        i = int(coords.split("/")[0])
    except ValueError:
        return name
    size = _file_samples(ds, name)
    a, b = i * size, min(ds.num_samples, (i + 1) * size)
    parts = [p["index"] for p in ds.attrs.get("parts", []) if p["start"] < b and p["start"] + p["samples"] > a]
    span = f"part {parts[0]}" if len(parts) == 1 else f"parts {parts[0]}-{parts[-1]}" if parts else "no part"
    return f"{name} samples {a}..{b - 1}, {span}"


def _files_for(ds: SingerDataset, name: str, a: int, b: int) -> str:
    """The file(s) holding samples [a, b) of array `name` (shards, or window files)."""
    arr = ds.arrays[name]
    size = _file_samples(ds, name)
    first, last = a // size, max(a, b - 1) // size
    tail = (0,) * (arr.ndim - 1)
    keys = [f"{name}/{arr.metadata.encode_chunk_key((i, *tail))}" for i in range(first, last + 1)]
    if len(keys) > 4:
        keys = [keys[0], f"... {len(keys) - 2} more ...", keys[-1]]
    return ", ".join(keys)


def _check_files(ds: SingerDataset, report: VerifyReport) -> None:
    root = ds.path
    try:
        sums = read_sums(root)
    except DatasetError as e:
        report.problems.append(str(e))
        return
    if sums is None:
        report.notes.append(f"no {SUMS_FILE} (written before file checksums existed): file-level check skipped")
        return
    for rel, digest in sums.items():
        p = root / rel
        if not p.is_file():
            report.problems.append(f"missing file {rel} ({_holder(rel, ds)})")
        elif file_sha256(p) != digest:
            report.problems.append(f"corrupt file {rel} ({_holder(rel, ds)}): sha256 differs from {SUMS_FILE}")
        else:
            report.files += 1
    listed = set(sums)
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root).as_posix()
        if p.is_file() and rel != SUMS_FILE and rel not in listed:
            report.problems.append(f"unexpected file {rel} (not in {SUMS_FILE})")


def _check_counts(ds: SingerDataset, report: VerifyReport) -> bool:
    """Layout and counts; returns whether the manifest's parts can be walked (contiguous, covering all samples)."""
    n, w = ds.num_samples, ds.params.steps
    if ds.attrs.get("num_samples") != n:
        report.problems.append(f"num_samples attribute is {ds.attrs.get('num_samples')}, arrays hold {n} samples")
    for k in ARRAY_NAMES:
        if ds.arrays[k].shape[0] != n:
            report.problems.append(f"array {k} holds {ds.arrays[k].shape[0]} samples, t holds {n}")
    ends = ds.chunk_ends
    if n % w or len(ends) != n // w or not np.array_equal(ends, np.arange(1, n // w + 1, dtype=np.int64) * w):
        report.problems.append(f"meta/chunk_ends ({len(ends)} windows) does not cut {n} samples into {w}-sample windows")
    if ds.attrs.get("num_windows") != len(ends):
        report.problems.append(f"num_windows attribute is {ds.attrs.get('num_windows')}, chunk_ends has {len(ends)}")
    start = 0
    for p in ds.attrs.get("parts", []):
        if p.get("start") != start or p.get("samples", 0) <= 0 or set(p.get("sha256", {})) != set(ARRAY_NAMES):
            report.problems.append(f"manifest entry of part {p.get('index')} is inconsistent (start {p.get('start')}, "
                                   f"expected {start}); the manifest is damaged")
            return False
        start += p["samples"]
    if start != n:
        report.problems.append(f"manifest parts cover {start} samples, the arrays hold {n}")
        return False
    return True


def _check_values(ds: SingerDataset, report: VerifyReport) -> None:
    """Part by part: decoded bytes against the manifest, then the writer's checks; builds the digest."""
    hashes = {k: hashlib.sha256() for k in ARRAY_NAMES}
    readable = True
    for p in ds.attrs["parts"]:
        a, b = p["start"], p["start"] + p["samples"]
        arrays: dict[str, np.ndarray] = {}
        for k in ARRAY_NAMES:
            try:
                data = np.asarray(ds.arrays[k][a:b])
            except Exception as e:  # zarr/numcodecs raise several types for undecodable chunks
                readable = False
                report.problems.append(f"part {p['index']}: cannot decode {k}[{a}:{b}] from {_files_for(ds, k, a, b)} "
                                       f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})")
                continue
            if array_sha256(data) != p["sha256"][k]:
                report.problems.append(f"part {p['index']}: {k}[{a}:{b}] does not match its sha256 "
                                       f"(stored in {_files_for(ds, k, a, b)})")
            arrays[k] = data
            hashes[k].update(np.ascontiguousarray(data, dtype=data.dtype.newbyteorder("<")).tobytes())
        if len(arrays) == len(ARRAY_NAMES):
            try:
                validate_batch(arrays, ds.params, f"part {p['index']}", p.get("action_low"), p.get("action_high"))
            except DatasetError as e:
                report.problems.append(str(e))
    if readable:
        head = {"schema_version": ds.attrs.get("schema_version"), "params": ds.attrs.get("params"),
                "scenes": ds.attrs.get("scenes"), "queries": ds.attrs.get("queries"),
                "chunk_ends": array_sha256(ds.chunk_ends), "arrays": {k: h.hexdigest() for k, h in hashes.items()}}
        report.content_digest = hashlib.sha256(json.dumps(head, sort_keys=True).encode()).hexdigest()[:32]


def _file_stats(root: Path) -> dict[str, tuple[int, int]]:
    """relative POSIX path -> (size, mtime_ns) of every file below `root` (os.scandir: ~7k files in tens of ms)."""
    out: dict[str, tuple[int, int]] = {}
    stack = [(root, "")]
    while stack:
        folder, prefix = stack.pop()
        with os.scandir(folder) as it:
            for e in it:
                if e.is_dir(follow_symlinks=False):
                    stack.append((Path(e.path), f"{prefix}{e.name}/"))
                elif e.is_file(follow_symlinks=False):
                    st = e.stat(follow_symlinks=False)
                    out[prefix + e.name] = (st.st_size, st.st_mtime_ns)
    return out


def _stamped_report(path: Path, stamp: Path) -> VerifyReport | None:
    """The report recorded in `stamp` when every file of `path` is as it was then, else None."""
    try:
        rec = json.loads(stamp.read_text())
        if rec.get("format") != STAMP_FORMAT or rec.get("schema_version") != SCHEMA_VERSION:
            return None
        stats = _file_stats(path)
        if stats != {k: tuple(v) for k, v in rec["files"].items()}:
            return None
        if any(file_sha256(path / rel) != digest for rel, digest in rec["racy"].items()):
            return None
        r = rec["report"]
    except (OSError, ValueError, KeyError, TypeError):
        return None  # no stamp, or one this code cannot read: the full pass decides
    return VerifyReport(path, samples=r["samples"], windows=r["windows"], parts=r["parts"], files=r["files"],
                        notes=[*r["notes"], "files unchanged (size, mtime) since the full verification recorded in "
                               f"{stamp.name}"], content_digest=r["content_digest"])


def _write_stamp(path: Path, stamp: Path, report: VerifyReport, stats: dict[str, tuple[int, int]],
                 began_ns: int) -> None:
    """Record a sound report and the file stats taken before the pass; best effort (a read-only folder keeps
    working, only without the shortcut)."""
    racy = {rel: file_sha256(path / rel) for rel, (_, mtime) in stats.items() if mtime >= began_ns - RACY_NS}
    rec = {"format": STAMP_FORMAT, "schema_version": SCHEMA_VERSION, "report": report.to_dict(),
           "files": stats, "racy": racy}
    tmp = stamp.with_name(f".{stamp.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(json.dumps(rec))
        os.replace(tmp, stamp)
    except OSError:
        tmp.unlink(missing_ok=True)


def verify_dataset(path: str | os.PathLike[str], stamp: str | os.PathLike[str] | None = None) -> VerifyReport:
    """Verify the dataset at `path` (see module docstring). Raises DatasetError only when `path` is not a
    readable SINGER dataset at all; everything else is collected in the report.

    stamp: a file outside the dataset folder: when it records a sound verification and no file of the
        dataset changed size or mtime since, its report is returned without the full pass; after a sound
        full pass it is (re)written. None: always the full pass.
    """
    path = Path(path)
    if stamp is not None and (cached := _stamped_report(path, Path(stamp))) is not None:
        return cached
    began_ns = time.time_ns()
    stats = _file_stats(path) if stamp is not None and path.is_dir() else None
    ds = SingerDataset.open(path)
    report = VerifyReport(path, samples=ds.num_samples, windows=ds.num_windows,
                          parts=len(ds.attrs.get("parts", [])))
    # The file hashes and the decoded values are independent passes over the same bytes: run them side by side
    # (hashlib and the Blosc decoder release the GIL on large buffers), the file problems listed first as before.
    files = VerifyReport(path, samples=0, windows=0, parts=0)
    with ThreadPoolExecutor(1, thread_name_prefix="singer-verify") as pool:
        hashing = pool.submit(_check_files, ds, files)
        if _check_counts(ds, report):
            _check_values(ds, report)
        hashing.result()
    report.problems[:0] = files.problems
    report.notes[:0] = files.notes
    report.files = files.files
    if stamp is not None and stats is not None and report.ok and report.content_digest is not None:
        _write_stamp(path, Path(stamp), report, stats, began_ns)
    return report


def content_digest(path: str | os.PathLike[str]) -> str:
    """The content digest of a dataset that verifies; raises DatasetError with the report's line otherwise."""
    report = verify_dataset(path)
    if not report.ok or report.content_digest is None:
        raise DatasetError(report.line())
    return report.content_digest


def verify_part(path: str | os.PathLike[str]) -> list[str]:
    """Problems of one staging part written by `ShardWriter` (its arrays against the sha256 in its attributes)."""
    import zarr
    from zarr.storage import LocalStore

    p = Path(path)
    try:
        g = zarr.open_group(LocalStore(p, read_only=True), mode="r")
        sums = g.attrs.asdict()["sha256"]
    except Exception as e:  # zarr raises several types for a damaged group
        return [f"part {p} is unreadable ({type(e).__name__})"]
    problems = []
    for k in ARRAY_NAMES:
        try:
            ok = k in g and array_sha256(np.asarray(g[k][...])) == sums.get(k)
        except Exception as e:  # undecodable chunk
            problems.append(f"part {p}: cannot decode {k} ({type(e).__name__})")
            continue
        if not ok:
            problems.append(f"part {p}: {k} does not match its sha256")
    return problems
