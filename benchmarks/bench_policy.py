"""SV-Net on CPU: onnxruntime vs PyTorch per-step latency at batch 1, the runtime loop, training throughput.

    python -m benchmarks.bench_policy [--threads 1] [--iters 500] [--rollouts 96] [--height 72 --width 128]
    python -m benchmarks.bench_policy --only train --threads 2 --batch 64 256 --repeat 3

Latency: the default SV-Net (random weights, real shapes) exported to ONNX; one policy call at batch 1,
median and p90 over `iters` calls after warm-up, torch and onnxruntime each on `threads` intra-op
threads; target <= 1 ms per step for onnxruntime. The full on-board step (perception normalise + turbo
+ features + ONNX) is timed too.

Training: samples/s of each stage (optimiser steps, fwd + bwd + Adam) at today's settings
(conf/train/default.yaml with conf/experiment/quick.yaml's train overrides: input pool 2) on a synthetic
dataset of the requested image size, ours (`singer_core.policy.train.train`: item tensors, channels-last)
beside the reference (the training loop as it was before it: `WindowBatches` through a DataLoader, the
model's raw forward, NCHW, reproduced below), in the same process, alternating which goes first, with
the load average before and after. Target: >= 2,000 samples/s per stage on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from torch.utils.data import BatchSampler, DataLoader, SubsetRandomSampler

from singer_core.data import DatasetParams, ShardWriter, SingerDataset, finalize_dataset
from singer_core.geometry import quat_from_euler
from singer_core.policy import (
    PolicyRuntime,
    RuntimeParams,
    SVNet,
    TrainParams,
    WindowBatches,
    export_onnx,
    onnx_parity_and_latency,
    onnx_session,
    train,
)
from singer_core.policy.batches import ItemTensors
from singer_core.policy.train import STAGES, compute_normalization, split_items
from singer_core.threads import torch_threads

CONF = Path(__file__).resolve().parents[1] / "conf"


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


def quick_params(**overrides) -> TrainParams:
    """Today's training settings: conf/train/default.yaml with the quick preset's `train:` overrides, then `overrides`."""
    base = OmegaConf.merge(OmegaConf.structured(TrainParams), OmegaConf.load(CONF / "train" / "default.yaml"),
                           OmegaConf.load(CONF / "experiment" / "quick.yaml").get("train", {}))
    return replace(OmegaConf.to_object(base), **overrides)


def reference_samples_per_s(ds: SingerDataset, params: TrainParams, steps: int, warmup: int,
                            device: str = "cpu") -> dict[str, float]:
    """The training loop as it was (up to 2026-12): samples/s of `steps` optimiser steps per stage, after `warmup`
    ({stage: samples/s, "<stage>_cpu": samples per CPU-second}).

    Per batch: `WindowBatches` fancy-indexes the raw arrays and builds the features in NumPy (float64),
    a DataLoader over a shuffled BatchSampler serves it, and the model takes raw inputs (normalising and
    input-pooling the full-size uint8 heatmaps every step), NCHW, per-parameter Adam. On CUDA the DataLoader
    pins its batches and each is copied to the device, as it was.
    """
    dev = torch.device(device)
    torch.manual_seed(params.seed)
    items, train_idx, _, _ = split_items(ds, params)
    batches = WindowBatches(ds, params.history_steps)
    model = SVNet(params.model_config(ds.params.image_height, ds.params.image_width))
    model.set_normalization(compute_normalization(ItemTensors.build(ds, params.history_steps, 1, train_idx, items,
                                                                    images=False), train_idx))
    model.to(dev)
    warmup = min(warmup, len(train_idx) // params.batch_size // 2)  # an epoch of big batches may be short
    out = {}
    for stage in STAGES:
        trained = [model.history, model.theta_head] if stage == "history" else [model.vision, model.command]
        frozen = [model.vision, model.command] if stage == "history" else [model.history, model.theta_head]
        for m, on in [(m, False) for m in frozen] + [(m, True) for m in trained]:
            m.requires_grad_(on)
        opt = torch.optim.Adam([p for m in trained for p in m.parameters()], lr=params.lr)
        gen = torch.Generator().manual_seed(params.seed * 1000 + STAGES.index(stage))
        sampler = BatchSampler(SubsetRandomSampler(train_idx.tolist(), generator=gen), params.batch_size, drop_last=True)
        model.train()
        for m in frozen:
            m.eval()
        t0, n = time.perf_counter(), 0
        run_loss = torch.zeros((), device=dev)
        for i, b in enumerate(DataLoader(batches, sampler=sampler, batch_size=None, pin_memory=dev.type == "cuda")):
            if i == warmup:
                float(run_loss)  # syncs a GPU
                t0, c0, n = time.perf_counter(), time.process_time(), 0
            if i >= warmup + steps:
                break
            b = {k: v.to(dev, non_blocking=True) for k, v in b.items()}
            if stage == "history":
                se = (model.theta_normalized(b["history"]) - model.normalize_target("theta", b["theta"])) ** 2
            else:
                se = (model.command_normalized(b["history"], b["image"], b["onboard"])
                      - model.normalize_target("action", b["action"])) ** 2
            loss = se.mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            run_loss += loss.detach()
            n += len(b["history"])
        float(run_loss)
        out[stage] = n / (time.perf_counter() - t0)
        out[f"{stage}_cpu"] = n / (time.process_time() - c0)
    return out


def training(ds: Path, params: TrainParams, steps: int, repeat: int, root: Path, device: str = "cpu") -> dict:
    """Ours vs the reference on the same dataset, settings and thread count, `repeat` times each, alternating
    the order; medians. Both warm up first (the first steps build oneDNN primitives): ours reports its second
    epoch of `steps` steps, the reference times `steps` steps after as many untimed ones.

    returns {"ours": {stage: samples/s, "<stage>_cpu": samples per CPU-second}, "reference": {...}, "ratio": {stage:
    ours / reference}, "runs": [...], "load": [before, after],
    "batch_size", "threads", "num_train_samples", "steps"}
    """
    load0, runs = os.getloadavg()[0], []
    two_epochs = replace(params, epochs_history=2, epochs_command=2, max_batches_per_epoch=steps)
    with torch_threads(params.cpu_threads):
        opened = SingerDataset.open(ds)
        for r in range(repeat):
            for who in (("ours", "reference") if r % 2 == 0 else ("reference", "ours")):
                if who == "ours":
                    res = train(opened, two_epochs, root / f"train-{r}", device)
                    last = {h["stage"]: h for h in res.history}  # each stage's second epoch
                    runs.append({"who": who, **{s: h["samples_per_s"] for s, h in last.items()},
                                 **{f"{s}_cpu": h["samples_per_cpu_s"] for s, h in last.items()}, "prepare_s": res.prepare_s})
                    n_train = res.num_train_samples
                else:
                    runs.append({"who": who, **reference_samples_per_s(opened, params, steps, steps, device)})
    keys = [*STAGES, *(f"{s}_cpu" for s in STAGES)]
    med = {who: {k: float(np.median([x[k] for x in runs if x["who"] == who])) for k in keys}
           for who in ("ours", "reference")}
    return {**med, "ratio": {s: med["ours"][s] / med["reference"][s] for s in STAGES}, "runs": runs,
            "load": [round(load0, 2), round(os.getloadavg()[0], 2)], "batch_size": params.batch_size,
            "threads": params.cpu_threads, "num_train_samples": n_train, "steps": steps, "device": device}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", choices=("latency", "train"), default=None)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--iters", type=int, default=500)
    ap.add_argument("--rollouts", type=int, default=96, help="synthetic rollouts of 2 windows (96: ~7,700 samples)")
    ap.add_argument("--batches", type=int, default=40, help="optimiser steps timed per stage")
    ap.add_argument("--batch", type=int, nargs="+", default=None, help="batch sizes (default: the config's)")
    ap.add_argument("--repeat", type=int, default=2, help="runs of ours and of the reference, alternating")
    ap.add_argument("--height", type=int, default=72)
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--device", default="cpu", help="training device (cpu, cuda)")
    ap.add_argument("--pinned", action="store_true", help="CUDA: tables in pinned host memory (train.data_on_device=false)")
    args = ap.parse_args()
    h, w = args.height, args.width
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        if args.only != "train":
            r = latency(h, w, args.threads, args.iters, root)
            print(f"SV-Net {h}x{w}, {r['parameters']:,} parameters, {args.threads} thread(s)")
            print(f"  parity  max |onnx - torch| = {r['parity']:.2e} (batch {r['parity_batch']})")
            print(f"  torch        median {r['torch_ms']:.3f} ms  p90 {r['torch_p90_ms']:.3f} ms")
            print(f"  onnxruntime  median {r['onnx_ms']:.3f} ms  p90 {r['onnx_p90_ms']:.3f} ms  "
                  f"(target <= 1 ms: {'met' if r['onnx_ms'] <= 1.0 else 'MISSED'})")
            print(f"  ratio torch / onnxruntime = {r['speedup']:.2f}x")
            print(f"  runtime step (perception + features + onnx) median {r['runtime_step_ms']:.3f} ms  "
                  f"p90 {r['runtime_step_p90_ms']:.3f} ms")
        if args.only == "latency":
            return
        ds = synthetic_dataset(root, args.rollouts, h, w)
        for batch in args.batch or [quick_params().batch_size]:
            params = quick_params(cpu_threads=args.threads, batch_size=batch, data_on_device=not args.pinned)
            r = training(ds, params, args.batches, args.repeat, root, args.device)
            where = args.device + (" (pinned host tables)" if args.pinned else "")
            print(f"training on {where} {h}x{w}, input pool {params.vision_input_pool}, batch {batch}, {args.threads} thread(s), "
                  f"{r['num_train_samples']} train samples, {args.batches} steps per stage, median of {args.repeat}; "
                  f"load {r['load'][0]} -> {r['load'][1]} on {os.cpu_count()} cores")
            for stage in STAGES:
                ours, ref = r["ours"][stage], r["reference"][stage]
                cpu = f"{r['ours'][stage + '_cpu']:.0f} / {r['reference'][stage + '_cpu']:.0f}"
                print(f"  {stage:8s} ours {ours:8.0f} samples/s   reference {ref:7.0f} samples/s   ratio {ours / ref:5.2f}x"
                      f"   (target >= 2,000: {'met' if ours >= 2000 else 'MISSED'})   per CPU-second ours / ref {cpu}")


if __name__ == "__main__":
    main()
