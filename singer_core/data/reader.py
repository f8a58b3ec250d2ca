"""Read a SINGER dataset: lazy Zarr arrays, windows, checksum verification, trajectory splits.

On-disk layout (one Zarr v3 group; N samples at `control_hz`, W = samples per window):

    <dataset>/zarr.json         group attributes: format "singer-dataset", schema_version, params,
                                num_samples, num_windows, config, scenes {id: name}, queries {id: text},
                                versions {numpy, zarr, numcodecs, torch, singer}, git_revision,
                                parts [{index, name, start, samples, windows, sha256 {array: hex},
                                        action_low, action_high}]
    <dataset>/SHA256SUMS        sha256 of every other file (`sha256sum -c` format; see data/verify.py)
    <dataset>/image/            [N, 3, H, W] uint8    turbo heatmap
    <dataset>/semantic/         [N, H, W]    float16  query similarity image
    <dataset>/state/            [N, 10]      float32  p m, v m/s (world, z down), q xyzw
    <dataset>/action/           [N, 4]       float32  normalized thrust, body rates rad/s
    <dataset>/theta/            [N, 2]       float32  mass kg, k_th
    <dataset>/t/                [N]          float32  s since rollout start
    <dataset>/{scene,query,tree,branch,rollout}_id/   [N] int32
    <dataset>/source/           [N]          int32    0 = expert rollout, k = DAgger round k
    <dataset>/meta/chunk_ends/  [N / W]      int64    cumulative end index of each window

Every array is chunked by one window along time (W samples), Blosc zstd. image and semantic (the
`window_files` arrays) are stored one window per file, `<array>/c/<window>/0/0[/0]`, which are hard links
to the staging parts' files (see data/writer.py); the light arrays are sharded by `shard_windows`
windows. Window i covers samples [chunk_ends[i-1], chunk_ends[i]) and comes from one rollout.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.storage import LocalStore

from singer_core.data.schema import (
    ARRAY_NAMES,
    DATASET_FORMAT,
    ID_KEYS,
    PART_FORMAT,
    SCHEMA_VERSION,
    SPECS,
    SPLIT_LEVELS,
    WINDOW_KEYS,
    DatasetError,
    DatasetParams,
    array_sha256,
)
from singer_core.errors import SingerError


class SingerDataset:
    """An opened dataset; arrays stay on disk until sliced (`ds["image"][a:b]` reads only those chunks)."""

    def __init__(self, path: Path, group: zarr.Group) -> None:
        self.path = path
        self.group = group
        self.attrs: dict[str, Any] = group.attrs.asdict()
        self.params = DatasetParams(**self.attrs["params"])
        self.arrays: dict[str, zarr.Array] = {k: group[k] for k in ARRAY_NAMES}
        self.chunk_ends: np.ndarray = np.asarray(group["meta/chunk_ends"][...], dtype=np.int64)
        self._window_ids: dict[str, np.ndarray] | None = None

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> SingerDataset:
        """Open `path` read-only; raises DatasetError unless it is a finalized dataset of this schema."""
        p = Path(path)
        if not p.is_dir():
            raise DatasetError(f"no SINGER dataset at {p}: the folder does not exist; run the dataset stage first")
        try:
            group = zarr.open_group(LocalStore(p, read_only=True), mode="r")
        except Exception as e:  # zarr raises several types for a folder without a group
            raise DatasetError(f"{p} is not a SINGER dataset (no Zarr group: {type(e).__name__})") from e
        attrs = group.attrs.asdict()
        fmt = attrs.get("format")
        if fmt == PART_FORMAT:
            raise DatasetError(f"{p} is a staging part, not a dataset; run finalize_dataset on its folder first")
        if fmt != DATASET_FORMAT:
            raise DatasetError(f"{p} is not a SINGER dataset (group attribute format={fmt!r}, expected "
                               f"{DATASET_FORMAT!r}); point to a folder written by finalize_dataset")
        version = attrs.get("schema_version")
        if version != SCHEMA_VERSION:
            raise DatasetError(
                f"dataset {p} has schema version {version}, this code reads {SCHEMA_VERSION}; regenerate it"
            )
        missing = [k for k in (*ARRAY_NAMES, "meta/chunk_ends") if k not in group]
        if missing:
            raise DatasetError(f"dataset {p} lacks arrays {missing}; it is damaged, regenerate it")
        try:
            params = DatasetParams(**attrs["params"])
        except (KeyError, TypeError, SingerError) as e:
            raise DatasetError(f"dataset {p} has unreadable layout params ({e}); it is damaged, regenerate it") from e
        for k in ARRAY_NAMES:  # the schema's dtypes only: nothing object-typed (pickled) is ever decoded
            arr, want = group[k], (params.trailing_shape(k), np.dtype(SPECS[k].dtype))
            if not isinstance(arr, zarr.Array) or (arr.shape[1:], arr.dtype) != want:
                found = (getattr(arr, "shape", None), getattr(arr, "dtype", type(arr).__name__))
                raise DatasetError(f"dataset {p}: array {k} is {found}, the schema says per-sample shape {want[0]} "
                                   f"dtype {want[1]}; it was not written by this schema, regenerate it")
        return cls(p, group)

    # -- sizes and tables ------------------------------------------------------------------------
    @property
    def num_samples(self) -> int:
        return int(self.arrays["t"].shape[0])

    @property
    def num_windows(self) -> int:
        return len(self.chunk_ends)

    @property
    def window_steps(self) -> int:
        return self.params.steps

    @property
    def scenes(self) -> dict[int, str]:
        """scene_id -> scene name."""
        return {int(k): v for k, v in self.attrs["scenes"].items()}

    @property
    def queries(self) -> dict[int, str]:
        """query_id -> query text."""
        return {int(k): v for k, v in self.attrs["queries"].items()}

    @property
    def config(self) -> dict[str, Any]:
        return self.attrs["config"]

    def __getitem__(self, name: str) -> zarr.Array:
        return self.arrays[name]

    # -- windows ---------------------------------------------------------------------------------
    def window_bounds(self, i: int) -> tuple[int, int]:
        """[start, end) sample indices of window i."""
        if not -self.num_windows <= i < self.num_windows:
            raise IndexError(f"window {i} out of range for {self.num_windows} windows in {self.path}")
        i %= self.num_windows
        return (int(self.chunk_ends[i - 1]) if i else 0), int(self.chunk_ends[i])

    def window(self, i: int, keys: tuple[str, ...] = ARRAY_NAMES) -> dict[str, np.ndarray]:
        """Arrays of window i: name -> [W, ...] (reads exactly one chunk per array)."""
        a, b = self.window_bounds(i)
        return {k: self.arrays[k][a:b] for k in keys}

    def window_ids(self) -> dict[str, np.ndarray]:
        """Per-window ids and source: key -> [num_windows] int32 (constant inside a window; see WINDOW_KEYS)."""
        if self._window_ids is None:
            starts = np.concatenate([[0], self.chunk_ends[:-1]])
            self._window_ids = {k: np.asarray(self.arrays[k][...])[starts] for k in WINDOW_KEYS}
        return self._window_ids

    def load(self, keys: tuple[str, ...] = ARRAY_NAMES) -> dict[str, np.ndarray]:
        """Whole arrays in memory: name -> [N, ...]."""
        return {k: self.arrays[k][...] for k in keys}

    def blocks(self, key: str) -> Iterator[tuple[int, np.ndarray]]:
        """Array `key` one Zarr shard (`shard_windows` windows where it is stored a window per file) at a time, in
        order: (first sample index, [S, ...] array).

        A whole-array pass (training's image table) then holds one shard of raw data at a time, and each
        read decodes whole shards (whole chunk files) only, with no Python per sample.
        """
        arr = self.arrays[key]
        step = int(arr.shards[0]) if arr.shards else self.params.shard_samples
        for a in range(0, int(arr.shape[0]), step):
            yield a, arr[a:a + step]

    def verify(self) -> None:
        """Recompute every part's sha256 from the dataset's arrays; raises DatasetError on the first mismatch."""
        for entry in self.attrs["parts"]:
            a, b = entry["start"], entry["start"] + entry["samples"]
            for k in ARRAY_NAMES:
                if array_sha256(self.arrays[k][a:b]) != entry["sha256"][k]:
                    raise DatasetError(
                        f"dataset {self.path}: {k}[{a}:{b}] (part {entry['index']}) does not match its sha256; "
                        f"the files are corrupt, regenerate the dataset"
                    )

    def __repr__(self) -> str:
        return f"SingerDataset({str(self.path)!r}, samples={self.num_samples}, windows={self.num_windows})"


def split_by_trajectory(
    dataset: SingerDataset, val_fraction: float, seed: int, level: str = "rollout"
) -> tuple[np.ndarray, np.ndarray]:
    """Split window indices into (train, val) so that no trajectory has windows on both sides.

    level: what counts as one trajectory: the ids up to and including `level` ("rollout" keeps a rollout
        whole; "branch" keeps all randomised rollouts of one RRT* branch together, a stricter split)
    returns: two sorted int64 arrays of window indices, disjoint, together all windows
    """
    if level not in SPLIT_LEVELS:
        raise DatasetError(f"split level must be one of {list(SPLIT_LEVELS)}, got {level!r}")
    if not 0.0 <= val_fraction < 1.0:
        raise DatasetError(f"val_fraction must be in [0, 1), got {val_fraction}")
    ids = dataset.window_ids()
    keys = ID_KEYS[: SPLIT_LEVELS.index(level) + 1]
    rows = np.stack([ids[k] for k in keys], axis=1)
    traj, inverse = np.unique(rows, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    n_traj = len(traj)
    n_val = int(round(val_fraction * n_traj))
    if val_fraction > 0:
        if n_traj < 2:
            raise DatasetError(
                f"cannot split {dataset.path}: it holds one {level} only; add data or set val_fraction=0"
            )
        n_val = min(max(n_val, 1), n_traj - 1)
    order = np.random.default_rng(seed).permutation(n_traj)
    is_val = np.zeros(n_traj, dtype=bool)
    is_val[order[:n_val]] = True
    windows = np.arange(dataset.num_windows, dtype=np.int64)
    return windows[~is_val[inverse]], windows[is_val[inverse]]
