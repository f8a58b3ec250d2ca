"""Every training item of a dataset as contiguous tensors, built once, and the per-stage tables steps gather from.

The readable reference is `WindowBatches` (features.py): per batch it fancy-indexes the raw arrays and
builds the features in NumPy, then the model normalises and input-pools the full-size heatmaps on every
step. Here the same features are built once for all items (vectorised, in chunks), the image array is
read `shard_windows` windows at a time and reduced on the way to sums of p x p pixel blocks (p =
`vision_input_pool`; exact integers), and each stage normalises what stays fixed during it once
(`StageTables`), so a training step is two `index_select`s and the network. The tests check that the
items equal `WindowBatches`' exactly and that the step's output equals `SVNet.forward`'s to 1e-5.

    item m:  history [15K] f32, onboard [8] f32, theta [2] f32, action [4] f32   (WindowBatches' values)
             image   [H/p, W/p, 3]  sums of p x p uint8 pixels, pixel-major (batches come out channels-last)
             goal    [3] f32 the (scene, query)'s centroid in the body frame, m (only for the state variant)
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from singer_core.data import SingerDataset, WindowDataset
from singer_core.errors import SingerError, require
from singer_core.policy.features import history_delta_steps, history_dim, history_features, onboard_from_state
from singer_core.policy.state_input import goal_in_body

FEATURE_CHUNK = 16384  # items per vectorised feature pass: bounds the float64 temporaries, not a tunable


def pixel_sum_dtype(pool: int) -> np.dtype:
    """Smallest dtype holding a sum of pool x pool uint8 pixels that torch indexes natively."""
    return np.dtype(np.uint8 if pool == 1 else np.int16 if 255 * pool * pool <= np.iinfo(np.int16).max else np.int32)


def pool_pixel_sums(images: np.ndarray, pool: int) -> np.ndarray:
    """images [S, 3, H, W] uint8 -> [S, H // pool, W // pool, 3] sums of pool x pool blocks (ragged edges dropped,
    as `AvgPool2d(pool)` drops them).

    One strided add per offset in the block (pool^2 passes over 1/pool^2 of the pixels each): 6x faster than
    a reduction over a reshaped view.
    """
    hp, wp = images.shape[2] // pool, images.shape[3] // pool
    offsets = [(i, j) for i in range(pool) for j in range(pool)]
    out = images[:, :, 0:hp * pool:pool, 0:wp * pool:pool].astype(pixel_sum_dtype(pool))
    for i, j in offsets[1:]:
        out += images[:, :, i:hp * pool:pool, j:wp * pool:pool]
    return np.ascontiguousarray(out.transpose(0, 2, 3, 1))


@dataclass
class ItemTensors:
    """All items of `WindowDataset(ds, None, history_delta_steps(K))` as tensors (see the module docstring).

    items: the WindowDataset (anchors [M], anchor_window [M], window ids) the rows follow
    history [M, 15K], onboard [M, 8], theta [M, 2], action [M, 4]: float32 physical units
    image: [M, H/p, W/p, 3] pixel-block sums (uint8 for p = 1, else int16/int32); pool: p
    counted: item indices whose full-size images went into `image_counts`; image_counts: [3, 256] int64
        histogram of their pixel values per channel (the exact image statistics of the training split)
    goal: [M, 3] float32 body-frame goal m (`goal_table`), or None when no centroids were given
    """

    items: WindowDataset
    history: torch.Tensor
    onboard: torch.Tensor
    theta: torch.Tensor
    action: torch.Tensor
    image: torch.Tensor
    pool: int
    counted: np.ndarray
    image_counts: np.ndarray
    goal: torch.Tensor | None = None

    @classmethod
    def build(cls, ds: SingerDataset, steps: int, pool: int, count: np.ndarray | None = None,
              items: WindowDataset | None = None, images: bool = True,
              goals: Mapping[tuple[str, str], Sequence[float]] | None = None) -> ItemTensors:
        """Read `ds` once into item tensors.

        count: item indices to histogram the images of (None: all); items: `ds`'s items if already made
        images: False keeps no image table (stage 1 needs only the histogram); `image` is then [M, 0, 0, 3]
        goals: (scene name, query) -> centroid [3] world m of every target in `ds`: builds the `goal` table
        """
        items = items if items is not None else WindowDataset(ds, None, history_delta_steps(steps))
        delta = {k: np.asarray(v, dtype=np.int64) for k, v in history_delta_steps(steps).items()}
        arrays = ds.load(("state", "t", "action", "theta"))
        anchors = np.asarray(items.anchors, dtype=np.int64)
        m = len(anchors)
        history = np.empty((m, history_dim(steps)), np.float32)
        onboard = np.empty((m, 8), np.float32)
        for a in range(0, m, FEATURE_CHUNK):  # the same calls policy_inputs makes, on many rows at once
            anc = anchors[a:a + FEATURE_CHUNK]
            ob = onboard_from_state(arrays["state"][anc[:, None] + delta["state"]])
            history[a:a + len(anc)] = history_features(arrays["t"][anc[:, None] + delta["t"]], ob,
                                                       arrays["action"][anc[:, None] + delta["action"]][:, :-1])
            onboard[a:a + len(anc)] = ob[:, -1]
        counted = np.arange(m, dtype=np.int64) if count is None else np.asarray(count, dtype=np.int64)
        image, counts = _image_table(ds, anchors, pool, counted, images)
        goal = None if goals is None else torch.from_numpy(goal_table(ds, anchors, arrays["state"][anchors], goals))
        return cls(items=items, history=torch.from_numpy(history), onboard=torch.from_numpy(onboard),
                   theta=torch.from_numpy(np.ascontiguousarray(arrays["theta"][anchors], np.float32)),
                   action=torch.from_numpy(np.ascontiguousarray(arrays["action"][anchors], np.float32)),
                   image=torch.from_numpy(image), pool=pool, counted=counted, image_counts=counts, goal=goal)

    def __len__(self) -> int:
        return len(self.history)

    @property
    def nbytes(self) -> int:
        return sum(t.numel() * t.element_size() for t in (self.history, self.onboard, self.theta, self.action,
                                                          self.image, self.goal) if t is not None)


def goal_table(ds: SingerDataset, anchors: np.ndarray, state: np.ndarray,
               goals: Mapping[tuple[str, str], Sequence[float]]) -> np.ndarray:
    """[M, 3] float32: each anchor's target centroid in its body frame (`goal_in_body`).

    state: [M, 10] the anchors' true states; goals: (scene name, query) -> centroid [3] world m. The dataset's
    scene_id / query_id map to names through its manifest (`ds.scenes`, `ds.queries`).
    """
    ids = ds.load(("scene_id", "query_id"))
    sid, qid = ids["scene_id"][anchors], ids["query_id"][anchors]
    centroid = np.full((len(anchors), 3), np.nan)
    for s, q in np.unique(np.stack([sid, qid], axis=1), axis=0):
        name = (ds.scenes[int(s)], ds.queries[int(q)])
        require(name in goals, SingerError, f"{ds.path}: samples of query '{name[1]}' in scene '{name[0]}' but no "
                f"centroid was given for it (got {sorted(goals)}); pass every training target's centroid stage")
        centroid[(sid == s) & (qid == q)] = np.asarray(goals[name], np.float64)
    return goal_in_body(state, centroid)


def _image_table(ds: SingerDataset, anchors: np.ndarray, pool: int, counted: np.ndarray,
                 keep: bool) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-block sums of every anchor's image [M, H/p, W/p, 3] (keep; else [M, 0, 0, 3]) and the [3, 256]
    histogram of the counted ones.

    Reads the image array one shard at a time (anchors are sorted: each shard's items are one slice).
    """
    h, w = ds.params.image_height, ds.params.image_width
    out = np.empty((len(anchors), h // pool, w // pool, 3) if keep else (len(anchors), 0, 0, 3), pixel_sum_dtype(pool))
    counts = np.zeros((3, 256), np.int64)
    if not keep and len(counted) == 0:
        return out, counts  # neither a table nor a histogram: no image to read
    is_counted = np.zeros(len(anchors), bool)
    is_counted[counted] = True
    for start, block in ds.blocks("image"):
        lo, hi = np.searchsorted(anchors, [start, start + len(block)])
        if lo == hi:
            continue
        sel = block[anchors[lo:hi] - start]
        if keep:
            out[lo:hi] = pool_pixel_sums(sel, pool)
        if not is_counted[lo:hi].any():
            continue
        cnt = torch.from_numpy(sel[is_counted[lo:hi]])
        for c in range(3):
            counts[c] += torch.bincount(cnt[:, c].reshape(-1), minlength=256).numpy()  # 3x NumPy's
    return out, counts


@dataclass
class StageTables:
    """What one stage's steps read per item, on the training device (built once per stage).

    vec: [M, D] float32 normalised model inputs and the normalised target in its last columns
    image: [M, H/p, W/p, 3] pixel-block sums (stage "command"), else None
    pinned: gather on the host into page-locked buffers and copy whole batches asynchronously (CUDA with the
        tables left in host memory); otherwise the tables already live on `device` and so does the gather
    """

    vec: torch.Tensor
    image: torch.Tensor | None
    device: torch.device
    pinned: bool = False

    @classmethod
    def place(cls, vec: torch.Tensor, image: torch.Tensor | None, device: torch.device,
              on_device: bool) -> StageTables:
        """Put the tables where the steps read them: all on `device` (CPU, or CUDA with on_device), else pinned."""
        if device.type != "cuda":
            return cls(vec.contiguous(), image, device)
        if on_device:
            return cls(vec.to(device), None if image is None else image.to(device), device)
        return cls(vec.contiguous().pin_memory(), None if image is None else image.pin_memory(), device, pinned=True)

    def gather(self, idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Rows `idx` (int64, on `device` unless pinned) -> (vec [B, D], image [B, ...] or None) on `device`."""
        if not self.pinned:
            return self.vec.index_select(0, idx), None if self.image is None else self.image.index_select(0, idx)
        out = []
        for t in (self.vec, self.image):
            if t is None:
                out.append(None)
                continue
            buf = torch.empty((len(idx), *t.shape[1:]), dtype=t.dtype, pin_memory=True)  # cached by torch's allocator
            torch.index_select(t, 0, idx, out=buf)
            out.append(buf.to(self.device, non_blocking=True))
        return out[0], out[1]


def epoch_batches(idx: np.ndarray, batch: int, gen: torch.Generator | None, device: torch.device,
                  on_host: bool = False) -> Iterator[torch.Tensor]:
    """Item indices of one epoch in batches: shuffled with `gen` dropping a ragged last batch (the order
    `SubsetRandomSampler(idx, gen)` + `BatchSampler(drop_last=True)` gives), else in order with it kept.

    The permutation is drawn on the CPU (the same order on any device); on_host keeps the batches there.
    """
    ids = torch.as_tensor(np.asarray(idx, dtype=np.int64))
    if gen is not None:
        ids = ids[torch.randperm(len(ids), generator=gen)]
    n = len(ids) // batch * batch if gen is not None and len(ids) >= batch else len(ids)
    ids = ids if on_host or device.type == "cpu" else ids.to(device, non_blocking=True)
    for a in range(0, n, batch):
        yield ids[a:a + batch]
