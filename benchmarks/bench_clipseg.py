"""CLIPSeg throughput at 352x352: PyTorch (fp16 on CUDA) and onnxruntime (CUDA provider) at several batch sizes.

    PYTHONPATH=$PWD python benchmarks/bench_clipseg.py --out clipseg_h100.json          # GPU: full size
    PYTHONPATH=$PWD python benchmarks/bench_clipseg.py --cpu-small --out clipseg_cpu.json  # CPU sanity check

The model is randomly initialised with the real CIDAS/clipseg-rd64-refined architecture (ViT-B/16 vision tower
at 352x352 = 22x22 patches + CLS, extract layers 3/6/9, reduce_dim 64, complex transposed convolution, FiLM
from a 512-d text embedding): throughput does not depend on the weights. `--cpu-small` swaps in a small
tower so the code path runs in seconds on a CPU. Imports only singer_core, torch, transformers, onnx and
onnxruntime (no Prefect/Hydra/Zarr), so it runs on a bare GPU machine.

Rows (images/s, median of --repeats timed runs of --iters calls after --warmup calls):
  torch_hf      transformers' own forward (all 12 layers, position embedding interpolated per call)
  torch         singer's CLIPSegLogits (fp16 on CUDA), pixel_values -> logits
  onnxruntime   the `export_onnx` model (fp16 on CUDA) in onnxruntime, I/O bound to CUDA tensors
  *_e2e         the factory path per frame: 8-bit 640x360 RGB on the device -> processor-exact preprocessing
                -> logits -> resized to 128x72 (CLIPSegBackend.score minus the copy to host)
Parity: max |onnxruntime - torch| logits at batch 1 and the largest batch, and the ONNX file size.

With --device cuda and an onnxruntime build without the CUDA execution provider (the device image's plain
`onnxruntime`), the onnxruntime rows run a float32 export on the CPU provider instead, with --onnx-cpu-iters calls
per run and one run (the full model takes seconds per batch there); the JSON says so under "onnx_note", and
parity is then CPU fp32 against PyTorch fp16 on the GPU.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch
import torch.nn.functional as F

from singer_core.perception.clipseg import CLIPSeg
from singer_core.perception.clipseg_onnx import CLIPSegOnnx, export_onnx
from singer_core.perception.clipseg_preprocess import PixelSpec, preprocess

# CIDAS/clipseg-rd64-refined: config.json (vision patch 16, complex transposed conv) + preprocessor_config.json
RD64_REFINED = dict(extract_layers=[3, 6, 9], reduce_dim=64, projection_dim=512, decoder_num_attention_heads=4,
                    decoder_intermediate_size=2048, conditional_layer=0, use_complex_transposed_convolution=True,
                    vision_config=dict(patch_size=16, image_size=224, hidden_size=768, intermediate_size=3072,
                                       num_hidden_layers=12, num_attention_heads=12),
                    text_config=dict(hidden_size=512, intermediate_size=2048, num_hidden_layers=12, num_attention_heads=8))
SMALL = dict(extract_layers=[1, 2, 3], reduce_dim=16, projection_dim=64, decoder_num_attention_heads=2,
             decoder_intermediate_size=64, conditional_layer=0, use_complex_transposed_convolution=True,
             vision_config=dict(patch_size=16, image_size=224, hidden_size=64, intermediate_size=128,
                                num_hidden_layers=4, num_attention_heads=2),
             text_config=dict(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2,
                              vocab_size=128, max_position_embeddings=16))
SPEC = PixelSpec(height=352, width=352, resample="bilinear", do_resize=True, do_rescale=True, rescale_factor=1 / 255,
                 do_normalize=True, mean=(0.485, 0.456, 0.406), std=(0.229, 0.224, 0.225))
FRAME_HW, POLICY_HW = (360, 640), (72, 128)


def build(arch: dict, device: str, dtype: str, attn: str) -> CLIPSeg:
    """Randomly initialised CLIPSegForImageSegmentation with ``arch``, wrapped like a loaded checkpoint."""
    from transformers import CLIPSegConfig, CLIPSegForImageSegmentation

    torch.manual_seed(0)
    cfg = CLIPSegConfig(**arch)
    cfg._attn_implementation = attn
    for sub in (cfg.vision_config, cfg.text_config):
        sub._attn_implementation = attn
    model = CLIPSegForImageSegmentation(cfg).eval()
    return CLIPSeg(model, None, SPEC, device, dtype=dtype)


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def throughput(fn, args: tuple, batch: int, device: torch.device, warmup: int, iters: int, repeats: int) -> float:
    """images/s: median over ``repeats`` runs of ``iters`` calls of fn(*args) (after ``warmup`` calls)."""
    for _ in range(warmup):
        fn(*args)
    sync(device)
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(iters):
            fn(*args)
        sync(device)
        rates.append(batch * iters / (time.perf_counter() - t0))
    return statistics.median(rates)


def hf_forward(ref: CLIPSeg, pixel_values: torch.Tensor, emb: torch.Tensor) -> torch.Tensor:
    """transformers' CLIPSegForImageSegmentation.forward with the embedding given (the reference row)."""
    return ref.model(pixel_values=pixel_values.to(ref.dtype), conditional_embeddings=emb.to(ref.dtype)).logits


def e2e(engine, frames: torch.Tensor, emb: torch.Tensor) -> torch.Tensor:
    """The perceive stage's per-frame work on the device (CLIPSegBackend.score without the host copy)."""
    pv = preprocess(frames, engine.spec)
    logits = engine.logits(pv, emb)
    return F.interpolate(logits[:, None], size=POLICY_HW, mode="bilinear", align_corners=False, antialias=True)[:, 0]


def _version(module: str) -> str | None:
    try:
        return __import__(module).__version__
    except ImportError:
        return None


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batches", default="1,8,32,64", help="comma-separated batch sizes")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--cpu-small", action="store_true", help="small towers on CPU (1 thread), batches 1,4: a quick sanity run")
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--iters", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=0, help="torch/onnxruntime CPU threads (0: library default)")
    ap.add_argument("--no-e2e", action="store_true", help="skip the factory-path rows")
    ap.add_argument("--onnx-cpu-iters", type=int, default=2,
                    help="calls per run for onnxruntime rows that fall back to the CPU provider (see above)")
    ap.add_argument("--onnx-cpu-batches", default="1,8", help="batch sizes of those CPU-provider rows")
    ap.add_argument("--out", type=Path, default=None, help="write the results as JSON here")
    args = ap.parse_args(argv)
    if args.cpu_small:
        args.device, arch = "cpu", SMALL
        batches = [1, 4] if args.batches == ap.get_default("batches") else [int(b) for b in args.batches.split(",")]
        args.iters, args.warmup = min(args.iters, 5), min(args.warmup, 2)
        args.threads = args.threads or 1  # a shared small CPU: more threads than free cores thrash
    else:
        arch, batches = RD64_REFINED, [int(b) for b in args.batches.split(",")]
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    dtype = "float16" if device.type == "cuda" else "float32"

    model = build(arch, args.device, dtype, "sdpa")  # model.model: transformers' module, sharing model.net's weights
    rows: dict[str, dict[int, float]] = {"torch_hf": {}, "torch": {}}
    parity, session, export_s, onnx_bytes, skipped, onnx_note = {}, None, None, None, "", ""
    onnx_dtype, onnx_run = dtype, None  # onnx_run: the timing settings of the onnxruntime rows when they differ
    onnx_batches = batches
    try:
        import onnxruntime as ort

        if device.type == "cuda" and "CUDAExecutionProvider" not in ort.get_available_providers():
            onnx_dtype = "float32"
            onnx_run = dict(warmup=1, iters=args.onnx_cpu_iters, repeats=1)
            onnx_batches = [b for b in batches if b in {int(x) for x in args.onnx_cpu_batches.split(",")}]
            onnx_note = (f"onnxruntime {ort.__version__} has no CUDAExecutionProvider (providers: "
                         f"{ort.get_available_providers()}): onnxruntime rows are a float32 export on the CPU provider, "
                         f"{args.onnx_cpu_iters} calls after 1 warm-up, one run, batches {onnx_batches}; parity is CPU "
                         f"fp32 vs torch fp16 (GPU)")
            print(onnx_note, file=sys.stderr)
    except ImportError:
        pass
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        try:
            path = export_onnx(model, Path(tmp) / "clipseg.onnx", onnx_dtype, opset=17)
            session = CLIPSegOnnx(path, args.device, threads=args.threads)
            export_s, onnx_bytes = round(time.perf_counter() - t0, 2), path.stat().st_size
            rows["onnxruntime"] = {}
        except (ImportError, RuntimeError) as e:  # no `onnx` (torch.onnx.export needs it) or no onnxruntime
            skipped = f"onnxruntime rows skipped: {type(e).__name__}: {e} (pip install onnx onnxruntime-gpu)"
            print(skipped, file=sys.stderr)
        if not args.no_e2e:
            rows["torch_e2e"] = {}
            if session is not None:
                rows["onnxruntime_e2e"] = {}
        gen = torch.Generator(device="cpu").manual_seed(0)
        for b in batches:
            pv = torch.randn(b, 3, 352, 352, generator=gen).to(device)
            emb = torch.randn(b, model.projection_dim, generator=gen).to(device)
            frames = torch.randint(0, 256, (b, *FRAME_HW, 3), dtype=torch.uint8, generator=gen).to(device)
            run = dict(warmup=args.warmup, iters=args.iters, repeats=args.repeats)
            orun = onnx_run or run
            onnx_here = session is not None and b in onnx_batches
            with torch.inference_mode():
                rows["torch_hf"][b] = throughput(hf_forward, (model, pv, emb), b, device, **run)
                rows["torch"][b] = throughput(model.logits, (pv, emb), b, device, **run)
                if onnx_here:
                    rows["onnxruntime"][b] = throughput(session.logits, (pv, emb), b, device, **orun)
                if not args.no_e2e:
                    rows["torch_e2e"][b] = throughput(e2e, (model, frames, emb), b, device, **run)
                    if onnx_here:
                        rows["onnxruntime_e2e"][b] = throughput(e2e, (session, frames, emb), b, device, **orun)
                if onnx_here and b in (onnx_batches[0], onnx_batches[-1]):
                    ref, got = model.logits(pv, emb), session.logits(pv, emb).to(device)
                    parity[b] = {"max_abs_diff": float((got - ref).abs().max()), "max_abs_logit": float(ref.abs().max())}
            print(f"batch {b:>3}: " + "  ".join(f"{k} {v[b]:,.0f}/s" for k, v in rows.items() if b in v), file=sys.stderr,
                  flush=True)

    result = {
        "architecture": "small (--cpu-small)" if args.cpu_small else "CIDAS/clipseg-rd64-refined (random init)",
        "input": [352, 352], "frame_hw": list(FRAME_HW), "policy_hw": list(POLICY_HW), "device": str(device),
        "device_name": torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor() or "cpu",
        "torch_dtype": dtype, "onnx_dtype": onnx_dtype, "providers": session.providers if session else [],
        "onnx_note": onnx_note, "onnx_timing": onnx_run,
        "threads": torch.get_num_threads(), "versions": {"torch": torch.__version__, "python": platform.python_version(),
                                                        **{m: _version(m) for m in ("transformers", "onnx", "onnxruntime")}},
        "iters": args.iters, "repeats": args.repeats, "export_s": export_s, "onnx_bytes": onnx_bytes, "skipped": skipped,
        "images_per_s": {k: {str(b): round(v, 1) for b, v in d.items()} for k, d in rows.items()},
        "parity": {str(b): v for b, v in parity.items()},
    }
    print(f"\nCLIPSeg {result['architecture']} on {result['device_name']} ({dtype}), images/s at 352x352")
    print(f"{'batch':>14}" + "".join(f"{b:>10}" for b in batches))
    for k, d in rows.items():
        print(f"{k:>14}" + "".join(f"{d[b]:>10,.0f}" if b in d else f"{'-':>10}" for b in batches))
    print("parity: " + ", ".join(f"batch {b}: max|diff| {v['max_abs_diff']:.2g} (max|logit| {v['max_abs_logit']:.3g})"
                                 for b, v in parity.items()))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1))
        print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main()
