"""Numba CPU compositor for `TorchSplatRenderer` (`render.cpu_compositor=numba`, the CPU default).

Why: the torch compositor pads every tile to a dense [pixels, pairs] block and evaluates all of it,
long after a pixel is opaque. Here each tile walks its depth-sorted pairs once, evaluates its ts*ts
pixels for each pair, skips pixels that have stopped and leaves the tile when all of them have; most
indoor pixels saturate on a wall within a few dozen pairs.

The arithmetic is the torch compositor's, op for op in float32 (`TorchSplatRenderer._composite` is the
reference; tests/render/test_numba_compositor.py checks they agree):

    dx, dy = (u - tile x0) - (i + 0.5), (v - tile y0) - (j + 0.5)            gaussian minus pixel centre
    alpha = min(alpha_max, exp(qy + dx h)), h = -0.5 a dx - b dy, qy = -0.5 c dy^2 + log opacity
    alpha <= alpha_min: skipped (torch's `threshold_` keeps only alpha > alpha_min)
    T_after = T_before (1 - alpha) <= transmittance_min: the pair adds nothing and the pixel stops
    out[tile, pixel, :] += T_before alpha feats[gaussian, :]

torch.cumprod on CPU keeps its running product in float64 and rounds each prefix to float32, so T here
is a float64 product of float32 (1 - alpha) factors, rounded to float32 where it is used. What is left
to differ is exp (libm's expf against torch's SLEEF, ~1 ulp) and the order of the feature sums (one
pair after another here, a bmm there): on the office scene at most 5e-7 in rgb and alpha, 6e-6 m in depth.
Each pixel's sum runs in a fixed order whatever the batch or thread count, so results are bit-identical
across both.

Threads follow torch.get_num_threads() (the factory pins it per worker). One thread runs the serial
kernel, compiled nogil, so several Python threads (Prefect's task pool) can render at once. More threads
run the prange kernel. numba picks its threading layer at the first parallel call: 'omp' here (no TBB
installed), which is thread-safe, but 'workqueue' where no OpenMP runtime is found, and workqueue aborts
on parallel launches from two threads at once. So parallel launches are serialised by a process-level
lock (`_PARALLEL_LOCK`) whatever the layer; that also keeps two renders from oversubscribing the cores.

Compilation is cached on disk (`cache=True`): next to this file (singer_core/render/__pycache__, i.e. in
the checkout for the editable install), else in numba's user-wide cache dir, else (nothing writable) not
at all, with a warning. Measured on the 2-core CPU box (numba 0.68.1): cold, the serial kernel compiles
in 2.4 s and the parallel one in 1.7 s, once per machine and source version; a warm process pays numba's
import (0.3-0.4 s) and 0.6 s at its first call (numba's runtime start-up and the cache load), then 0.01 s
for the other kernel.
"""

from __future__ import annotations

import threading
import warnings
from collections.abc import Callable

import numba
import numpy as np
import torch
from numba import prange
from numba.cpython.unsafe.numbers import trailing_zeros  # count of trailing zero bits (LLVM cttz)

_PARALLEL_LOCK = threading.Lock()  # one parallel launch at a time per process (see the module docstring)


def _jit(**options) -> Callable:
    """numba.njit with cache=True, falling back to no cache when no cache directory is writable.

    numba raises at decoration time when neither the source tree nor its user-wide cache dir can be
    written (read-only install and home); rendering should still work then, only compiling each run.
    """

    def wrap(fn: Callable) -> Callable:
        try:
            return numba.njit(cache=True, **options)(fn)
        except RuntimeError as e:  # "cannot cache function ...: no locator available"
            warnings.warn(f"numba compositor: on-disk cache unavailable ({e}); compiling on every run", stacklevel=2)
            return numba.njit(cache=False, **options)(fn)

    return wrap


@_jit(nogil=True)
def _tile_starts(key: np.ndarray, n_tiles: int) -> np.ndarray:
    """key: [P] tile key of each pair, sorted -> [n_tiles + 1] start of each tile's run of pairs."""
    starts = np.zeros(n_tiles + 1, np.int64)
    for k in range(key.shape[0]):
        starts[key[k] + 1] += 1
    for t in range(n_tiles):
        starts[t + 1] += starts[t]
    return starts


@_jit(nogil=True, inline="always")
def _composite_tile(
    out: np.ndarray, tile: int, lo: int, hi: int, row: np.ndarray, geom: np.ndarray, feats: np.ndarray,
    tiles_x: int, tiles_y: int, ts: int, alpha_min: np.float32, alpha_max: np.float32, t_min: np.float32,
    trans: np.ndarray, la: np.ndarray,
) -> None:  # fmt: skip
    """Composite pairs lo..hi (front to back) into out[tile]'s ts*ts pixels.

    trans: [ts*ts] float64 scratch (running transmittance; 0 once the pixel has stopped); la: [ts*ts] float32
    scratch (log alpha of the current pair). Most pairs reach alpha_min at only a few of the tile's pixels (3.7
    of 16 on the standard preset's frames, none for 40 % of the pairs), so log alpha is computed for a block of
    up to 64 pixels in a branch-free loop that also sets a bit for each pixel where log alpha > log(alpha_min) -
    1e-3, and exp and the blend then run only over the set bits: below the cut exp(log alpha) < alpha_min even
    with exp's rounding, so the skip is exactly torch's `alpha <= alpha_min`. Inlined, so the callers' literal
    tile size (4, the default) lets LLVM unroll and vectorise the pixel loops: together 1.44x on the standard
    preset's shard frames, bit-identical (other tile sizes run as fast as before).
    """
    npix = ts * ts
    n_feat = feats.shape[1]
    half = np.float32(0.5)
    neg_half = np.float32(-0.5)
    one = np.float32(1.0)
    la_cut = np.float32(np.log(np.float64(alpha_min)) - 1e-3)
    ox = np.float32((tile % tiles_x) * ts)
    oy = np.float32((tile // tiles_x) % tiles_y * ts)
    rows = max(1, 64 // ts)  # pixel rows per block: one 64-bit mask each
    for p in range(npix):
        trans[p] = 1.0
    live = npix
    for k in range(lo, hi):
        g = row[k]
        gx = geom[g, 0] - ox
        gy = geom[g, 1] - oy
        a, b, log_o = geom[g, 2], geom[g, 3], geom[g, 5]
        hc = neg_half * geom[g, 4]
        for j0 in range(0, ts, rows):
            first = j0 * ts
            mask = np.uint64(0)
            for j in range(j0, min(j0 + rows, ts)):
                dy = gy - (np.float32(j) + half)
                qy = (dy * dy) * hc + log_o
                bdy = dy * b
                for i in range(ts):
                    dx = gx - (np.float32(i) + half)
                    h = (dx * a) * neg_half - bdy
                    v = qy + dx * h
                    p = j * ts + i
                    la[p] = v
                    mask |= np.uint64(v > la_cut) << np.uint64(p - first)
            while mask:
                p = first + trailing_zeros(mask)
                mask &= mask - np.uint64(1)
                t_before = trans[p]
                if t_before == 0.0:
                    continue
                alpha = np.exp(la[p])
                if alpha > alpha_max:
                    alpha = alpha_max
                if alpha <= alpha_min:
                    continue
                t_after = t_before * np.float64(one - alpha)
                if np.float32(t_after) <= t_min:  # torch's t_after > transmittance_min mask, in float32
                    trans[p] = 0.0
                    live -= 1
                    continue
                w = np.float32(t_before) * alpha
                for f in range(n_feat):
                    out[tile, p, f] += w * feats[g, f]
                trans[p] = t_after
        if live == 0:
            break


@_jit(nogil=True)
def _composite_tiles(
    out: np.ndarray, first: int, step: int, starts: np.ndarray, row: np.ndarray, geom: np.ndarray, feats: np.ndarray,
    tiles_x: int, tiles_y: int, ts: int, alpha_min: np.float32, alpha_max: np.float32, t_min: np.float32,
) -> None:  # fmt: skip
    """Tiles first, first + step, ... with their own scratch; the default tile size runs as a literal (see
    `_composite_tile`), any other as an argument."""
    trans = np.empty(ts * ts, np.float64)
    la = np.empty(ts * ts, np.float32)
    for t in range(first, out.shape[0], step):
        if starts[t + 1] > starts[t]:
            if ts == 4:
                _composite_tile(out, t, starts[t], starts[t + 1], row, geom, feats, tiles_x, tiles_y, 4,
                                alpha_min, alpha_max, t_min, trans, la)  # fmt: skip
            else:
                _composite_tile(out, t, starts[t], starts[t + 1], row, geom, feats, tiles_x, tiles_y, ts,
                                alpha_min, alpha_max, t_min, trans, la)  # fmt: skip


@_jit(nogil=True)
def _composite_serial(
    out: np.ndarray, row: np.ndarray, key: np.ndarray, geom: np.ndarray, feats: np.ndarray, tiles_x: int,
    tiles_y: int, ts: int, alpha_min: np.float32, alpha_max: np.float32, t_min: np.float32,
) -> None:  # fmt: skip
    """All tiles in order on the calling thread (no GIL held)."""
    starts = _tile_starts(key, out.shape[0])
    _composite_tiles(out, 0, 1, starts, row, geom, feats, tiles_x, tiles_y, ts, alpha_min, alpha_max, t_min)


@_jit(nogil=True, parallel=True)
def _composite_parallel(
    out: np.ndarray, row: np.ndarray, key: np.ndarray, geom: np.ndarray, feats: np.ndarray, tiles_x: int,
    tiles_y: int, ts: int, alpha_min: np.float32, alpha_max: np.float32, t_min: np.float32, n_workers: int,
) -> None:  # fmt: skip
    """Tiles dealt round-robin to n_workers prange iterations (one per thread): neighbouring tiles cost alike,
    so the loads even out. (n_workers is an argument: numba.get_num_threads() inside would defeat the cache.)"""
    starts = _tile_starts(key, out.shape[0])
    for w in prange(n_workers):
        _composite_tiles(out, w, n_workers, starts, row, geom, feats, tiles_x, tiles_y, ts, alpha_min, alpha_max,
                         t_min)  # fmt: skip


@_jit(nogil=True)
def _bin_pairs(
    bidx: np.ndarray, x0: np.ndarray, x1: np.ndarray, y0: np.ndarray, y1: np.ndarray, tiles_x: int, tiles_y: int,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Gaussian-tile pairs grouped by tile key, in visible-Gaussian (depth) order inside each tile.

    bidx: [M] camera of each visible Gaussian (rows arrive depth-sorted); x0..y1: [M] its tile rectangle
    [x0, x1) x [y0, y1). A counting sort over keys (camera * tiles_y + ty) * tiles_x + tx: what a stable sort of
    the pairs by key gives, since pairs are generated in row order, without sorting.
    Returns row [P] int64 and key [P] int32.
    """
    m = bidx.shape[0]
    n_keys = (np.int64(bidx.max()) + 1) * tiles_x * tiles_y if m else np.int64(1)
    counts = np.zeros(n_keys + 1, np.int64)
    for g in range(m):
        base = np.int64(bidx[g]) * tiles_y
        for ty in range(y0[g], y1[g]):
            k = (base + ty) * tiles_x
            for tx in range(x0[g], x1[g]):
                counts[k + tx + 1] += 1
    for t in range(n_keys):
        counts[t + 1] += counts[t]
    total = counts[n_keys]
    row = np.empty(total, np.int64)
    key = np.empty(total, np.int32)
    fill = counts[:n_keys].copy()
    for g in range(m):
        base = np.int64(bidx[g]) * tiles_y
        for ty in range(y0[g], y1[g]):
            k = (base + ty) * tiles_x
            for tx in range(x0[g], x1[g]):
                at = fill[k + tx]
                row[at] = g
                key[at] = k + tx
                fill[k + tx] = at + 1
    return row, key


def bin_pairs(bidx: torch.Tensor, rect: tuple[torch.Tensor, ...], tiles_x: int, tiles_y: int) -> tuple[torch.Tensor, torch.Tensor]:
    """`TorchSplatRenderer._bin`'s (row, key) on CPU by a counting sort (see `_bin_pairs`); rect: int32 x0, x1, y0, y1."""
    row, key = _bin_pairs(bidx.to(torch.int32).numpy(), *(r.contiguous().numpy() for r in rect), tiles_x, tiles_y)
    return torch.from_numpy(row), torch.from_numpy(key)


def composite(
    out: torch.Tensor,
    row: torch.Tensor,
    key: torch.Tensor,
    geom: torch.Tensor,
    feats: torch.Tensor,
    tiles: tuple[int, int, int],
    limits: tuple[float, float, float],
) -> None:
    """Front-to-back compositing into out [tiles, ts*ts, F] (float32, CPU, contiguous; in place).

    row, key: [P] visible-Gaussian row and tile key of each pair, sorted by (camera, tile, depth);
    geom: [M, 6] (u, v, conic a, b, c, log opacity) px; feats: [M, F]; tiles: (tiles_x, tiles_y, tile_size);
    limits: (alpha_min, alpha_max, transmittance_min).
    """
    args = (
        out.numpy(),
        row.numpy(),
        key.to(torch.int32).numpy(),  # one compiled signature whatever key width _bin chose
        geom.contiguous().numpy(),
        feats.contiguous().numpy(),
        *tiles,
        *(np.float32(x) for x in limits),  # float32 like torch's scalar arguments
    )
    n = min(torch.get_num_threads(), numba.config.NUMBA_NUM_THREADS)
    if n <= 1:
        _composite_serial(*args)
        return
    with _PARALLEL_LOCK:
        numba.set_num_threads(n)
        _composite_parallel(*args, n)
