"""Write a SINGER dataset: per-batch parts staged atomically, then one consolidated Zarr v3 group.

Design (two phases, so that "one dataset = one Zarr v3 group" holds for the product):

1. `ShardWriter.write(index, batch, ...)` validates one batch of windows (a batch of rollouts from
   the factory) and writes it as a complete Zarr v3 group `<staging>/part-<index:06d>/` — the same
   arrays, chunking and codecs as the dataset (the heavy `window_files` arrays, image and semantic,
   one window per file; the light ones in `shard_windows`-long shards), plus attributes: schema
   version, layout params, sample and window counts, the sha256 of every array's bytes and the
   id -> text tables it uses. The group is built in `<staging>/.tmp-part-...` and moved into place
   with `os.replace` of the directory, so writers of different indices (threads, processes, machines
   sharing a folder) never touch the same files and a crash never leaves a half-written part under a
   `part-*` name; on an exception the temporary folder is removed.
2. `finalize_dataset(staging, out, ...)` checks the parts (expected indices present, same layout,
   checksums recomputed from the bytes read back) and assembles their windows in ascending part index
   — a deterministic order that does not depend on which writer finished first — into one group with
   window-long chunks, writes `meta/chunk_ends`, and records the manifest (each part's index, first
   sample, counts, sha256 per array and action bounds) in the group attributes, and the sha256 of every
   file in `SHA256SUMS` (`sha256sum -c` format). That group is built in a temporary sibling folder and
   renamed into place as well. The light arrays are decoded and re-encoded into `shard_windows`-long
   shards. The heavy ones are not: parts hold whole windows, so the dataset's chunk file k of image or
   semantic is, byte for byte, chunk file k - (the part's first window) of one part, and once the part's
   decoded sha256 matches, its chunk files are hard-linked into place (`os.link`; a byte copy where
   linking fails, e.g. across file systems). The parts and the datasets made from them then share those
   files' bytes on disk. A part whose layout or codecs differ from the dataset's (written by older code)
   is decoded and written instead. zarr writes a chunk by writing a new file and renaming it over the old
   one, which breaks the link; an in-place edit of a file's bytes would change every dataset and part
   that links it (`singer verify` names such a file).

The product opens with plain `zarr.open_group(path, mode="r")` (or `xarray.open_zarr(path,
consolidated=False)`: every array has dimension names); `SingerDataset.verify()` re-checks the
manifest checksums and `singer_core.data.verify.verify_dataset` everything (files, counts, values).
Same inputs give byte-identical files: the attributes hold no time stamps.
"""

from __future__ import annotations

import errno
import json
import os
import re
import shutil
import tempfile
import uuid
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.codecs import BloscCodec
from zarr.storage import LocalStore

from singer_core.data.schema import (
    ARRAYS,
    DATASET_FORMAT,
    PART_FORMAT,
    SCHEMA_VERSION,
    ArraySpec,
    DatasetError,
    DatasetParams,
    array_sha256,
    git_revision,
    package_versions,
    validate_batch,
)
from singer_core.data.verify import write_sums

PART_RE = re.compile(r"^part-(\d{6})$")
_DENIED = (errno.EACCES, errno.EPERM, errno.EROFS)


def _denied(path: Path) -> DatasetError:
    return DatasetError(f"cannot write dataset to {path}: permission denied; set paths.artifacts to a writable folder")


def _ensure_writable_dir(path: Path) -> None:
    """Create `path` and prove a file can be made in it (os.access lies for root and read-only mounts)."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".probe-", dir=path)
        os.close(fd)
        os.unlink(probe)
    except PermissionError as e:
        raise _denied(path) from e
    except OSError as e:
        if e.errno in _DENIED:
            raise _denied(path) from e
        raise DatasetError(
            f"cannot write dataset to {path}: {e.strerror}; set paths.artifacts to a writable folder"
        ) from e


def compressor(dtype: str | np.dtype, level: int) -> BloscCodec:
    """Blosc zstd at `level`: byte shuffle for multi-byte types, none for bytes. (zarr's default for 1-byte types is
    bitshuffle, which splits the turbo images' bit planes apart: 8.9 MB against 5.4 MB unshuffled for a quick-preset
    part's images at level 5, and twice the CPU.)"""
    return BloscCodec(cname="zstd", clevel=level, shuffle="noshuffle" if np.dtype(dtype).itemsize == 1 else "shuffle")


def _create_array(group: zarr.Group, spec: ArraySpec, params: DatasetParams, shard_len: int, **kw: Any) -> zarr.Array:
    """Array `spec.name` in `group` with window chunks, in `shard_len`-sample shards unless `spec.window_files`
    (one window per file: a part's chunk files are then the dataset's, see `_link_windows`). kw: data, or shape
    and dtype."""
    trailing = params.trailing_shape(spec.name)
    return group.create_array(
        spec.name,
        chunks=(params.steps, *trailing),
        shards=None if spec.window_files else (shard_len, *trailing),
        compressors=compressor(spec.dtype, params.compression_level),
        fill_value=0,
        dimension_names=spec.dims,
        attributes={"description": spec.description, "columns": list(spec.columns)},
        **kw,
    )


def _write_arrays(
    group: zarr.Group, arrays: Mapping[str, np.ndarray], params: DatasetParams, shard_len: int
) -> None:
    """Create every schema array in `group` (window chunks; light arrays in `shard_len`-sample shards)."""
    for spec in ARRAYS:
        _create_array(group, spec, params, shard_len, data=arrays[spec.name])


def _replace_dir(tmp: Path, dst: Path, overwrite: bool, what: str) -> None:
    """Atomically move the finished folder `tmp` to `dst`; an existing `dst` is moved aside first."""
    if dst.exists():
        if not overwrite:
            shutil.rmtree(tmp, ignore_errors=True)
            raise DatasetError(f"{what} already exists at {dst}; pass overwrite=True or delete it")
        old = dst.with_name(f".{dst.name}.old-{uuid.uuid4().hex[:8]}")
        os.replace(dst, old)
        os.replace(tmp, dst)
        shutil.rmtree(old, ignore_errors=True)
    else:
        try:
            os.replace(tmp, dst)
        except OSError as e:  # another writer published the same index in the meantime
            shutil.rmtree(tmp, ignore_errors=True)
            if e.errno in (errno.ENOTEMPTY, errno.EEXIST):
                raise DatasetError(f"{what} already exists at {dst} (written concurrently); delete it first") from e
            raise


def _id_table(table: Mapping[int, str], used: np.ndarray, key: str, where: str) -> dict[str, str]:
    """JSON form {"3": "office chair"} of the entries used by `used` ids; every used id must have one."""
    used_ids = set(np.unique(used).tolist())
    missing = sorted(used_ids - {int(k) for k in table})
    if missing:
        raise DatasetError(f"{where}: {key} ids {missing} have no entry in the {key[:-3]} table; pass their names")
    return {str(int(k)): str(v) for k, v in sorted(table.items(), key=lambda kv: int(kv[0])) if int(k) in used_ids}


class ShardWriter:
    """Writes validated batches of windows as atomic parts under `staging_dir` (see module docstring).

    action_low/action_high: [4] inclusive bounds on [thrust, wx, wy, wz], checked on every batch
    """

    def __init__(
        self,
        staging_dir: str | os.PathLike[str],
        params: DatasetParams,
        action_low: Sequence[float] | None = None,
        action_high: Sequence[float] | None = None,
    ) -> None:
        self.staging_dir = Path(staging_dir)
        self.params = params
        self.action_low = None if action_low is None else [float(v) for v in action_low]
        self.action_high = None if action_high is None else [float(v) for v in action_high]
        _ensure_writable_dir(self.staging_dir)

    def part_path(self, index: int) -> Path:
        return self.staging_dir / f"part-{index:06d}"

    def write(
        self,
        index: int,
        batch: Mapping[str, np.ndarray],
        scenes: Mapping[int, str],
        queries: Mapping[int, str],
        overwrite: bool = False,
    ) -> Path:
        """Validate `batch` (schema names -> [N, ...]) and publish it as part `index`; returns the part folder.

        scenes/queries: id -> scene name / query text for every scene_id / query_id in the batch
        """
        if not 0 <= index < 1_000_000:
            raise DatasetError(f"shard index must be in 0..999999, got {index}")
        where = f"shard {index}"
        arrays = validate_batch(batch, self.params, where, self.action_low, self.action_high)
        n = len(arrays["t"])
        attrs: dict[str, Any] = {
            "format": PART_FORMAT,
            "schema_version": SCHEMA_VERSION,
            "index": index,
            "params": asdict(self.params),
            "samples": n,
            "windows": n // self.params.steps,
            "sha256": {k: array_sha256(v) for k, v in arrays.items()},
            "action_low": self.action_low,
            "action_high": self.action_high,
            "scenes": _id_table(scenes, arrays["scene_id"], "scene_id", where),
            "queries": _id_table(queries, arrays["query_id"], "query_id", where),
        }
        dst = self.part_path(index)
        if dst.exists() and not overwrite:
            raise DatasetError(f"part {index} already exists at {dst}; pass overwrite=True or delete it")
        tmp = self.staging_dir / f".tmp-part-{index:06d}-{uuid.uuid4().hex[:8]}"
        try:
            group = zarr.open_group(LocalStore(tmp), mode="w-", zarr_format=3, attributes=attrs)
            _write_arrays(group, arrays, self.params, min(n, self.params.shard_samples))
        except BaseException as e:
            shutil.rmtree(tmp, ignore_errors=True)
            if isinstance(e, PermissionError):
                raise _denied(self.staging_dir) from e
            raise
        _replace_dir(tmp, dst, overwrite, f"part {index}")
        return dst


def list_parts(staging_dir: str | os.PathLike[str]) -> dict[int, Path]:
    """Published parts under `staging_dir`, by index (temporary folders of running writers are skipped)."""
    root = Path(staging_dir)
    if not root.is_dir():
        return {}
    found = {int(m.group(1)): p for p in root.iterdir() if (m := PART_RE.match(p.name)) and p.is_dir()}
    return dict(sorted(found.items()))


def _open_part(path: Path, params: DatasetParams) -> zarr.Group:
    try:
        g = zarr.open_group(LocalStore(path, read_only=True), mode="r")
    except Exception as e:  # zarr raises several types for a folder without a group
        raise DatasetError(f"{path} is not a readable dataset part ({type(e).__name__}); rewrite that shard") from e
    a = g.attrs.asdict()
    if a.get("format") != PART_FORMAT or a.get("schema_version") != SCHEMA_VERSION:
        raise DatasetError(
            f"{path} has format {a.get('format')!r} schema {a.get('schema_version')!r}, "
            f"this code reads {PART_FORMAT!r} schema {SCHEMA_VERSION}; rewrite that shard"
        )
    if a.get("params") != asdict(params):
        raise DatasetError(f"{path} was written with dataset params {a.get('params')}, finalize got {asdict(params)}")
    return g


def finalize_dataset(
    staging_dir: str | os.PathLike[str],
    out_path: str | os.PathLike[str],
    params: DatasetParams,
    config: Mapping[str, Any] | None = None,
    expected_parts: Sequence[int] | int | None = None,
    overwrite: bool = False,
    remove_parts: bool = False,
) -> Path:
    """Assemble the parts in `staging_dir` into the dataset group `out_path`; returns `out_path`.

    config: the resolved, JSON-able config that produced the data (stored as the `config` attribute)
    expected_parts: indices (or a count n meaning 0..n-1) that must all be present; None takes what exists
    remove_parts: delete `staging_dir` once the dataset is in place
    """
    out = Path(out_path)
    try:
        config_json = json.loads(json.dumps(dict(config or {})))
    except (TypeError, ValueError) as e:
        raise DatasetError(
            f"config is not JSON-serialisable ({e}); pass OmegaConf.to_container(cfg, resolve=True)"
        ) from e
    parts = list_parts(staging_dir)
    if expected_parts is not None:
        want = list(range(expected_parts)) if isinstance(expected_parts, int) else sorted(expected_parts)
        missing = sorted(set(want) - set(parts))
        if missing:
            raise DatasetError(f"{staging_dir}: parts {missing} are missing; rerun their writers before finalizing")
        parts = {i: parts[i] for i in want}
    if not parts:
        raise DatasetError(f"no dataset parts under {staging_dir}; write shards with ShardWriter first")
    groups = {i: _open_part(p, params) for i, p in parts.items()}

    # Manifest and id tables, in part-index order.
    manifest, scenes, queries, start = [], {}, {}, 0
    for i, g in groups.items():
        a = g.attrs.asdict()
        for table, name in ((scenes, "scenes"), (queries, "queries")):
            for k, v in a[name].items():
                if table.setdefault(k, v) != v:
                    raise DatasetError(f"part {i}: {name[:-1]} id {k} is {v!r}, an earlier part says {table[k]!r}")
        manifest.append({"index": i, "name": parts[i].name, "start": start, "samples": a["samples"],
                         "windows": a["windows"], "sha256": a["sha256"],
                         "action_low": a.get("action_low"), "action_high": a.get("action_high")})
        start += a["samples"]
    n = start
    attrs = {
        "format": DATASET_FORMAT,
        "schema_version": SCHEMA_VERSION,
        "params": asdict(params),
        "num_samples": n,
        "num_windows": n // params.steps,
        "config": config_json,
        "scenes": dict(sorted(scenes.items(), key=lambda kv: int(kv[0]))),
        "queries": dict(sorted(queries.items(), key=lambda kv: int(kv[0]))),
        "versions": package_versions(),
        "git_revision": git_revision(),
        "parts": manifest,
    }

    _ensure_writable_dir(out.parent)
    tmp = out.parent / f".{out.name}.tmp-{uuid.uuid4().hex[:8]}"
    try:
        root = zarr.open_group(LocalStore(tmp), mode="w-", zarr_format=3, attributes=attrs)
        _copy_parts(root, groups, manifest, params, n)
        ends = np.arange(1, n // params.steps + 1, dtype=np.int64) * params.steps
        root.require_group("meta").create_array(
            "chunk_ends", data=ends, chunks=(max(len(ends), 1),), dimension_names=("window",),
            compressors=compressor(ends.dtype, params.compression_level),
            attributes={"description": "cumulative end sample index of each window (exclusive)"},
        )
        write_sums(tmp)  # per-file sha256 (SHA256SUMS), for `singer verify` and `sha256sum -c`
    except BaseException as e:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(e, PermissionError):
            raise _denied(out.parent) from e
        raise
    _replace_dir(tmp, out, overwrite, "dataset")
    if remove_parts:
        shutil.rmtree(staging_dir, ignore_errors=True)
    return out


def _copy_parts(
    root: zarr.Group, groups: Mapping[int, zarr.Group], manifest: list[dict], params: DatasetParams, n: int
) -> None:
    """Every array part by part into `root`: the heavy `window_files` arrays by linking the parts' chunk files, the
    others re-encoded into whole shards; each part's decoded bytes are checked against its sha256 first."""
    for spec in ARRAYS:
        dst = _create_array(root, spec, params, params.shard_samples, shape=(n, *params.trailing_shape(spec.name)),
                            dtype=spec.dtype)
        parts = ((entry, *_part_array(groups[entry["index"]], entry, spec, params)) for entry in manifest)
        if spec.window_files:
            _link_windows(dst, parts, params.steps)
        else:
            _stream_shards(dst, parts, params.shard_samples, n)


def _part_array(g: zarr.Group, entry: dict, spec: ArraySpec, params: DatasetParams) -> tuple[zarr.Array, np.ndarray]:
    """Part `entry`'s array `spec.name` and its decoded data, refused unless dtype, shape and sha256 match."""
    where = f"part {entry['index']}/{spec.name}"
    src = g[spec.name]
    try:
        data = src[...]
    except Exception as e:  # zarr/numcodecs raise several types for undecodable chunks
        raise DatasetError(f"{where}: cannot decode its chunks ({type(e).__name__}); rewrite that shard") from e
    if data.dtype != np.dtype(spec.dtype) or data.shape != (entry["samples"], *params.trailing_shape(spec.name)):
        raise DatasetError(f"{where} has {data.dtype} {data.shape}; rewrite that shard")
    if array_sha256(data) != entry["sha256"][spec.name]:
        raise DatasetError(f"{where}: bytes do not match the recorded sha256; rewrite that shard")
    return src, data


def _array_dir(arr: zarr.Array) -> Path:
    """The folder of `arr` in its LocalStore (its zarr.json and chunk files)."""
    return Path(arr.store_path.store.root) / arr.store_path.path


def _layout(arr: zarr.Array) -> dict:
    """What decides an array's chunk files' bytes and names: everything in its metadata but shape and attributes."""
    return {k: v for k, v in arr.metadata.to_dict().items() if k not in ("shape", "attributes")}


def _link_windows(dst: zarr.Array, parts: Iterable[tuple[dict, zarr.Array, np.ndarray]], steps: int) -> None:
    """Hard-link each part's chunk files (one window each) to their place in `dst`; a byte copy where `os.link`
    fails (another file system, no link support); decode + write for a part of another layout (older code).

    Chunk file names come from the arrays' own metadata (`chunk_key_encoding`); a chunk zarr did not write (all
    fill value) stays absent and reads back as fill value in the dataset as in the part."""
    layout, dst_dir, tail = _layout(dst), _array_dir(dst), (0,) * (dst.ndim - 1)
    for entry, src, data in parts:
        first = entry["start"] // steps
        if _layout(src) != layout or entry["start"] % steps:
            dst[entry["start"]:entry["start"] + len(data)] = data
            continue
        src_dir = _array_dir(src)
        for k in range(len(data) // steps):
            f = src_dir / src.metadata.encode_chunk_key((k, *tail))
            if not f.is_file():
                continue
            to = dst_dir / dst.metadata.encode_chunk_key((first + k, *tail))
            to.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.link(f, to)
            except OSError:
                shutil.copyfile(f, to)


def _stream_shards(dst: zarr.Array, parts: Iterable[tuple[dict, zarr.Array, np.ndarray]], s: int, n: int) -> None:
    """Write the parts' data into `dst` in whole `s`-sample shards (the last one may be shorter)."""
    pending: list[np.ndarray] = []
    written = buffered = 0
    for _entry, _src, data in parts:
        pending.append(data)
        buffered += len(data)
        while buffered >= s or (buffered and written + buffered == n):
            block = np.concatenate(pending) if len(pending) > 1 else pending[0]
            take = min(s, len(block))
            dst[written:written + take] = block[:take]
            written += take
            rest = block[take:]
            pending, buffered = ([rest] if len(rest) else []), len(rest)
