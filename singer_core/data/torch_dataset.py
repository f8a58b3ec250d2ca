"""`WindowDataset`: a PyTorch view of a SINGER dataset, by whole windows or by anchored sample stacks.

Two modes:
- `delta_steps=None`: item i is window `windows[i]` whole: name -> [W, ...] tensors.
- `delta_steps={"image": [-3, -2, -1, 0], "action": [0, 1, ..., 7]}` (LeRobot's `delta_timestamps`,
  in control steps; `delta_steps_from_timestamps` converts seconds): item i is one anchor sample t and
  each named array is stacked at t + offsets -> [len(offsets), ...]. Only anchors whose every offset
  stays inside the anchor's window are used, so no item ever crosses a chunk end (no stitching of two
  rollouts). `history_horizon_steps(history, horizon)` builds the usual policy request.

Every item also carries `window_index`, `anchor_index` (absolute sample index; the window start in
whole-window mode) and the window's ids as 0-d int64 tensors. Tensors keep the stored dtypes
(image uint8, semantic float16, the rest float32/int32); normalisation is the policy's business.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from singer_core.data.reader import SingerDataset
from singer_core.data.schema import ARRAY_NAMES, WINDOW_KEYS, DatasetError


def history_horizon_steps(
    history: int, horizon: int, obs_keys: Sequence[str] = ("image", "semantic", "state"), action_key: str = "action"
) -> dict[str, list[int]]:
    """Offsets for a policy that sees `history` past steps plus the current one and predicts `horizon` actions."""
    if history < 0 or horizon < 1:
        raise DatasetError(f"policy history must be >= 0 and horizon >= 1 steps, got {history} and {horizon}")
    out = {k: list(range(-history, 1)) for k in obs_keys}
    out[action_key] = list(range(horizon))
    return out


def delta_steps_from_timestamps(
    delta_timestamps: Mapping[str, Sequence[float]], control_hz: float
) -> dict[str, list[int]]:
    """LeRobot-style offsets in seconds -> offsets in steps; each must land on a sample (1e-4 step tolerance)."""
    out: dict[str, list[int]] = {}
    for k, ts in delta_timestamps.items():
        steps = [float(t) * control_hz for t in ts]
        bad = [t for t, s in zip(ts, steps) if not math.isclose(s, round(s), abs_tol=1e-4)]
        if bad:
            raise DatasetError(f"delta_timestamps[{k!r}] values {bad} s are not multiples of 1/{control_hz} s")
        out[k] = [int(round(s)) for s in steps]
    return out


class WindowDataset(Dataset):
    """Windows or anchored sample stacks of a `SingerDataset` (see module docstring).

    dataset: an opened dataset or its path (a path keeps the object cheap to pickle for DataLoader workers)
    windows: window indices to draw from (e.g. one side of `split_by_trajectory`); None = all
    delta_steps: name -> integer step offsets; None = whole windows
    keys: arrays returned in whole-window mode (default: all)
    in_memory: load the needed arrays once instead of decoding a chunk per item
    """

    def __init__(
        self,
        dataset: SingerDataset | str | os.PathLike[str],
        windows: Sequence[int] | np.ndarray | None = None,
        delta_steps: Mapping[str, Sequence[int]] | None = None,
        keys: Sequence[str] | None = None,
        in_memory: bool = False,
    ) -> None:
        ds = dataset if isinstance(dataset, SingerDataset) else SingerDataset.open(dataset)
        self._path = Path(ds.path)
        self._ds: SingerDataset | None = ds
        nw = ds.num_windows
        self.windows = np.arange(nw, dtype=np.int64) if windows is None else np.asarray(windows, dtype=np.int64)
        if self.windows.size and (self.windows.min() < 0 or self.windows.max() >= nw):
            raise DatasetError(f"window indices must be in [0, {nw}) for {self._path}")
        if delta_steps is None:
            self.delta_steps = None
            self.keys = tuple(ARRAY_NAMES if keys is None else keys)
        else:
            self.delta_steps = {k: np.asarray(v, dtype=np.int64) for k, v in delta_steps.items()}
            self.keys = tuple(self.delta_steps)
        unknown = [k for k in self.keys if k not in ARRAY_NAMES]
        if unknown or any(v.size == 0 for v in (self.delta_steps or {}).values()):
            raise DatasetError(
                f"WindowDataset keys must be non-empty requests among {list(ARRAY_NAMES)}, got unknown {unknown}"
            )

        ends = ds.chunk_ends
        starts = np.concatenate([[0], ends[:-1]])
        self.window_start, self.window_end = starts[self.windows], ends[self.windows]
        self.window_ids = {k: v[self.windows] for k, v in ds.window_ids().items()}
        if self.delta_steps is None:
            self.anchors = self.window_start.copy()
            self.anchor_window = np.arange(len(self.windows), dtype=np.int64)
        else:
            lo = min(int(v.min()) for v in self.delta_steps.values())
            hi = max(int(v.max()) for v in self.delta_steps.values())
            first, last = self.window_start - lo, self.window_end - 1 - hi
            counts = np.maximum(last - first + 1, 0)
            if self.windows.size and counts.min() == 0:
                span = hi - lo + 1
                raise DatasetError(
                    f"delta_steps span {span} steps ({lo}..{hi}) but a window holds {ds.window_steps}; "
                    f"shorten the policy history/horizon or lengthen dataset.window_s"
                )
            self.anchor_window = np.repeat(np.arange(len(self.windows), dtype=np.int64), counts)
            offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
            self.anchors = first[self.anchor_window] + offsets
        self._cache = ds.load(self.keys) if in_memory else None

    def __len__(self) -> int:
        return len(self.anchors)

    def item_indices(self, i: int) -> dict[str, np.ndarray]:
        """Absolute sample indices item i reads, per array: name -> [T]."""
        a = int(self.anchors[i])
        if self.delta_steps is None:
            w = int(self.anchor_window[i])
            idx = np.arange(self.window_start[w], self.window_end[w])
            return {k: idx for k in self.keys}
        return {k: a + off for k, off in self.delta_steps.items()}

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        if not -len(self) <= i < len(self):
            raise IndexError(f"item {i} out of range for {len(self)} items")
        i %= len(self)
        w = int(self.anchor_window[i])
        out: dict[str, torch.Tensor] = {}
        for k, idx in self.item_indices(i).items():
            a, b = int(idx.min()), int(idx.max()) + 1
            block = self._cache[k][a:b] if self._cache is not None else self._dataset().arrays[k][a:b]
            out[k] = torch.from_numpy(np.ascontiguousarray(block[idx - a]))
        out["window_index"] = torch.tensor(int(self.windows[w]))
        out["anchor_index"] = torch.tensor(int(self.anchors[i]))
        for k in WINDOW_KEYS:  # per-window ids and source, as scalars
            out[k] = torch.tensor(int(self.window_ids[k][w]))
        return out

    def _dataset(self) -> SingerDataset:
        if self._ds is None:  # reopened lazily in each DataLoader worker
            self._ds = SingerDataset.open(self._path)
        return self._ds

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_ds"] = None
        return state
