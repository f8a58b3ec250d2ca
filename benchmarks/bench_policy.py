"""SV-Net on CPU: onnxruntime vs PyTorch per-step latency at batch 1, the runtime loop, training throughput.

    python -m benchmarks.bench_policy [--threads 1] [--iters 500] [--rollouts 16] [--height 72 --width 128]

Latency: the default SV-Net (random weights, real shapes) exported to ONNX; one policy call at batch 1,
median and p90 over `iters` calls after warm-up, torch and onnxruntime each on `threads` intra-op
threads; target <= 1 ms per step for onnxruntime. The full on-board step (perception normalise + turbo
+ features + ONNX) is timed too. Training: samples/s of each stage on a synthetic dataset of the
requested image size, batch 64 (the default TrainParams widths).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from singer_core.data import DatasetParams, ShardWriter, finalize_dataset
from singer_core.geometry import quat_from_euler
from singer_core.policy import (
    PolicyRuntime,
    RuntimeParams,
    SVNet,
    TrainParams,
    export_onnx,
    onnx_parity_and_latency,
    onnx_session,
    train,
)


def synthetic_dataset(root: Path, rollouts: int, h: int, w: int, seed: int = 0) -> Path:
    """Random but schema-valid rollouts of two 2 s windows each (throughput does not depend on content)."""
    params = DatasetParams(image_height=h, image_width=w, compression_level=1)
    rng = np.random.default_rng(seed)
    n = rollouts * 2 * params.steps
    rid = np.repeat(np.arange(rollouts), 2 * params.steps)
    batch = {
        "image": rng.integers(0, 256, (n, 3, h, w), dtype=np.uint8),
        "semantic": rng.random((n, h, w)).astype(np.float16),
        "state": np.concatenate([rng.normal(size=(n, 6)), quat_from_euler(*rng.normal(0, 0.2, (3, n)))], axis=1),
        "action": rng.uniform([0.2, -1, -1, -1], [0.8, 1, 1, 1], (n, 4)),
        "theta": np.repeat(rng.uniform([0.8, 20.0], [1.5, 35.0], (rollouts, 2)), 2 * params.steps, axis=0),
        "t": np.tile(np.arange(2 * params.steps) / params.control_hz, rollouts),
        "scene_id": np.zeros(n, np.int32), "query_id": np.zeros(n, np.int32), "tree_id": np.zeros(n, np.int32),
        "branch_id": rid, "rollout_id": rid,
    }
    ShardWriter(root / "staging", params).write(0, batch, {0: "bench"}, {0: "bench"})
    return finalize_dataset(root / "staging", root / "bench.zarr", params)


def stats_model(h: int, w: int) -> SVNet:
    """Default-width SV-Net with plausible normalisation statistics."""
    torch.manual_seed(0)
    m = SVNet(TrainParams().model_config(h, w)).eval()
    m.set_normalization({"action": (torch.tensor([0.45, 0, 0, 0]), torch.tensor([0.1, 0.5, 0.5, 0.5]))})
    return m


def runtime_step_ms(sess, h: int, w: int, iters: int) -> np.ndarray:
    """Per-step wall time of PolicyRuntime.step at batch 1, with a semantic frame every step (the worst case)."""
    rt = PolicyRuntime(sess, RuntimeParams(perception_hz=20.0))
    state, rng = rt.reset(1), np.random.default_rng(0)
    obs = np.array([[1.5, 0, 0, 0, 0, 0, 0, 1]], np.float32)
    frames = rng.random((iters + 20, 1, h, w)).astype(np.float32)
    out = []
    for i in range(iters + 20):
        t0 = time.perf_counter()
        state, _ = rt.step(state, obs, frames[i], i * rt.dt)
        out.append((time.perf_counter() - t0) * 1e3)
    return np.asarray(out[20:])


def latency(h: int = 72, w: int = 128, threads: int = 1, iters: int = 500, root: Path | None = None) -> dict:
    """Batch-1 policy latency, torch vs onnxruntime on the same exported SV-Net, and the full runtime step.

    Shared by this script and `singer bench policy`. root: where the ONNX file goes (a temporary folder
    when None). torch's thread count is restored afterwards. Returns {"h", "w", "threads", "parameters",
    "parity", "parity_batch", "torch_ms", "torch_p90_ms", "onnx_ms", "onnx_p90_ms", "speedup",
    "runtime_step_ms", "runtime_step_p90_ms"} (medians unless named p90).
    """
    if root is None:
        with tempfile.TemporaryDirectory() as tmp:
            return latency(h, w, threads, iters, Path(tmp))
    prev = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        model = stats_model(h, w)
        path = export_onnx(model, root / "policy.onnx")
        rep = onnx_parity_and_latency(model, path, batch=8, iters=iters, threads=threads)
        rt = runtime_step_ms(onnx_session(path, threads), h, w, min(iters, 200))
    finally:
        torch.set_num_threads(prev)
    return {
        "h": h, "w": w, "threads": threads, "parameters": sum(p.numel() for p in model.parameters()),
        "parity": rep.max_abs_diff, "parity_batch": rep.batch, "torch_ms": rep.torch_ms_median,
        "torch_p90_ms": rep.torch_ms_p90, "onnx_ms": rep.onnx_ms_median, "onnx_p90_ms": rep.onnx_ms_p90,
        "speedup": rep.speedup, "runtime_step_ms": float(np.median(rt)), "runtime_step_p90_ms": float(np.percentile(rt, 90)),
    }  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--iters", type=int, default=500)
    ap.add_argument("--rollouts", type=int, default=16)
    ap.add_argument("--batches", type=int, default=20, help="optimiser steps timed per stage")
    ap.add_argument("--height", type=int, default=72)
    ap.add_argument("--width", type=int, default=128)
    args = ap.parse_args()
    h, w = args.height, args.width
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        r = latency(h, w, args.threads, args.iters, root)
        print(f"SV-Net {h}x{w}, {r['parameters']:,} parameters, {args.threads} thread(s)")
        print(f"  parity  max |onnx - torch| = {r['parity']:.2e} (batch {r['parity_batch']})")
        print(f"  torch        median {r['torch_ms']:.3f} ms  p90 {r['torch_p90_ms']:.3f} ms")
        print(f"  onnxruntime  median {r['onnx_ms']:.3f} ms  p90 {r['onnx_p90_ms']:.3f} ms  "
              f"(target <= 1 ms: {'met' if r['onnx_ms'] <= 1.0 else 'MISSED'})")
        print(f"  ratio torch / onnxruntime = {r['speedup']:.2f}x")
        print(f"  runtime step (perception + features + onnx) median {r['runtime_step_ms']:.3f} ms  "
              f"p90 {r['runtime_step_p90_ms']:.3f} ms")

        ds = synthetic_dataset(root, args.rollouts, h, w)
        params = TrainParams(epochs_history=1, epochs_command=1, max_batches_per_epoch=args.batches,
                             cpu_threads=args.threads, val_fraction=0.25)
        t0 = time.perf_counter()
        res = train(ds, params, root / "train")
        print(f"training on {res.num_train_samples} samples, batch {params.batch_size}, {args.batches} steps per "
              f"stage ({time.perf_counter() - t0:.1f} s with data loading and validation)")
        for stage, sps in res.samples_per_s.items():
            print(f"  {stage:8s} {sps:9.0f} samples/s")


if __name__ == "__main__":
    main()
