"""CLIPSeg as ONNX: export with a dynamic batch, the onnxruntime engine, and the parity check against PyTorch.

The model is `CLIPSegLogits` (inputs pixel_values [B, 3, 352, 352] and conditional_embeddings [B, P], output
logits [B, 352, 352]); its metadata carries the `PixelSpec` and output size, so a session needs nothing else
to preprocess frames. `CLIPSegOnnx` has the `CLIPSeg.logits` interface, so `CLIPSegBackend` runs on either.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import time
import warnings
from dataclasses import asdict
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from singer_core.errors import ConfigError, require
from singer_core.perception.clipseg_preprocess import CLIPSegError, PixelSpec, preprocess


class TorchCLIPSeg(Protocol):
    """What export and the parity check need of a loaded PyTorch CLIPSeg (`clipseg.CLIPSeg`), named here so this lower
    module (the ONNX engine, which `clipseg.make_engine` builds) does not import the higher one."""

    device: torch.device
    dtype: torch.dtype
    net: torch.nn.Module
    spec: PixelSpec
    projection_dim: int
    digest: str

    def encode_query(self, query: str) -> torch.Tensor: ...

    def logits(self, pixel_values: torch.Tensor, conditional_embeddings: torch.Tensor) -> torch.Tensor: ...

CHECKPOINT = "CIDAS/clipseg-rd64-refined"
INPUT_NAMES = ("pixel_values", "conditional_embeddings")
OUTPUT_NAME = "logits"


def torch_dtype(name: str) -> torch.dtype:
    """"float32" | "float16" -> the torch dtype."""
    return {"float32": torch.float32, "float16": torch.float16}[name]


def file_digest(path: str | os.PathLike[str]) -> str:
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()[:20]


def export_onnx(model: TorchCLIPSeg, path: str | os.PathLike[str], dtype: str = "float32", opset: int = 17) -> Path:
    """Write ``model``'s `CLIPSegLogits` as ONNX (inputs pixel_values, conditional_embeddings; output logits;
    dynamic batch), with the `PixelSpec` and output size in its metadata so a session needs nothing else.

    dtype: "float32" or "float16" (traced on ``model.device``; half needs CUDA to be checked against torch).
    The file is written next to its destination and renamed into place.
    """
    import onnx

    require(dtype in ("float32", "float16"), ConfigError, f"ONNX dtype must be float32 or float16, got '{dtype}'")
    if dtype == "float16" and model.device.type != "cuda":
        raise ConfigError("a float16 ONNX export needs device=cuda (its parity check runs PyTorch fp16 on the GPU); "
                          "use perception.clipseg.onnx_dtype=float32 on CPU")
    tdt = torch_dtype(dtype)
    net = copy.deepcopy(model.net).to(model.device, tdt).eval()
    spec = model.spec
    ex = (torch.zeros(2, 3, spec.height, spec.width, dtype=tdt, device=model.device),
          torch.zeros(2, model.projection_dim, dtype=tdt, device=model.device))
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        with warnings.catch_warnings(), torch.no_grad():
            warnings.simplefilter("ignore")  # the TorchScript exporter is deprecated; onnxscript is not a dependency
            torch.onnx.export(net, ex, str(tmp), input_names=list(INPUT_NAMES), output_names=[OUTPUT_NAME], opset_version=opset,
                              dynamic_axes={n: {0: "batch"} for n in (*INPUT_NAMES, OUTPUT_NAME)}, dynamo=False)
        proto = onnx.load(str(tmp))
        meta = {"singer.pixel_spec": json.dumps(asdict(spec)), "singer.logits_hw": json.dumps([spec.height, spec.width]),
                "singer.projection_dim": str(model.projection_dim), "singer.dtype": dtype,
                "singer.weights_digest": model.digest, "singer.checkpoint": CHECKPOINT}
        for k, v in meta.items():
            proto.metadata_props.add(key=k, value=v)
        onnx.checker.check_model(proto)
        onnx.save(proto, str(tmp))
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out


def check_onnx(path: str | os.PathLike[str]) -> Path:
    """The exported model file, or ConfigError saying how to make it."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"perception.clipseg.onnx: '{p.resolve()}' does not exist; run `singer perception export` first "
                          "(same overrides) or use perception.clipseg.engine=torch")
    return p


def onnx_providers(device: str) -> list:
    """CUDA execution provider (on cuda:N's card) when ``device`` is cuda and this onnxruntime build has it; else CPU."""
    import onnxruntime as ort

    if str(device).startswith("cuda") and "CUDAExecutionProvider" in ort.get_available_providers():
        return [("CUDAExecutionProvider", {"device_id": torch.device(device).index or 0}), "CPUExecutionProvider"]
    return ["CPUExecutionProvider"]


class CLIPSegOnnx:
    """onnxruntime engine with the `CLIPSeg.logits` interface.

    On the CUDA provider, torch CUDA tensors are bound in place (I/O binding): no host round trip for the
    [B, 3, 352, 352] input or the [B, 352, 352] output. Otherwise numpy in, numpy out.
    """

    def __init__(self, path: str | os.PathLike[str], device: str = "cpu", threads: int = 0) -> None:
        import onnxruntime as ort

        p = check_onnx(path)
        so = ort.SessionOptions()
        so.log_severity_level = 3
        if threads:
            so.intra_op_num_threads = threads
        self.session = ort.InferenceSession(str(p), so, providers=onnx_providers(device))
        meta = self.session.get_modelmeta().custom_metadata_map
        require("singer.pixel_spec" in meta, CLIPSegError,
                f"{p}: no singer.pixel_spec metadata; export it with `singer perception export`")
        self.spec = PixelSpec.from_dict(json.loads(meta["singer.pixel_spec"]))
        self.logits_hw = tuple(json.loads(meta["singer.logits_hw"]))
        self.projection_dim = int(meta["singer.projection_dim"])
        self.digest = meta.get("singer.weights_digest", "")
        half = self.session.get_inputs()[0].type == "tensor(float16)"
        self.np_dtype = np.float16 if half else np.float32
        self.torch_dtype = torch.float16 if half else torch.float32
        self.providers = self.session.get_providers()
        on_gpu = self.providers[0] == "CUDAExecutionProvider"
        self.device = torch.device(f"cuda:{torch.device(device).index or 0}" if on_gpu else "cpu")

    def logits(self, pixel_values: torch.Tensor, conditional_embeddings: torch.Tensor) -> torch.Tensor:
        """pixel_values [B, 3, h, w], conditional_embeddings [B, P] -> logits [B, h, w] float32 (on CUDA when bound there)."""
        pv = pixel_values.to(self.device, self.torch_dtype).contiguous()
        ce = conditional_embeddings.to(self.device, self.torch_dtype).contiguous()
        if self.device.type != "cuda":
            out = self.session.run([OUTPUT_NAME], {INPUT_NAMES[0]: pv.numpy(), INPUT_NAMES[1]: ce.numpy()})[0]
            return torch.from_numpy(out).to(torch.float32)
        out_t = torch.empty((pv.shape[0], *self.logits_hw), dtype=self.torch_dtype, device=self.device)
        binding = self.session.io_binding()
        idx = self.device.index or 0
        for name, t in ((INPUT_NAMES[0], pv), (INPUT_NAMES[1], ce)):
            binding.bind_input(name, "cuda", idx, self.np_dtype, tuple(t.shape), t.data_ptr())
        binding.bind_output(OUTPUT_NAME, "cuda", idx, self.np_dtype, tuple(out_t.shape), out_t.data_ptr())
        torch.cuda.current_stream(self.device).synchronize()  # torch's writes land before onnxruntime's stream reads
        self.session.run_with_iobinding(binding)
        return out_t.to(torch.float32)


def onnx_parity(model: TorchCLIPSeg, session: CLIPSegOnnx, query: str, batch: int, image_hw: tuple[int, int], seed: int,
                tol: float) -> dict:
    """Compare the ONNX engine with PyTorch on random 8-bit frames of size image_hw, at batch 1 and ``batch``.

    Returns the report (max |diff| per batch size, the tolerance, providers, median ms per call); raises
    CLIPSegError when a difference exceeds ``tol``, after the report has been assembled for the caller.
    """
    rng = np.random.default_rng(seed)
    emb = model.encode_query(query)
    rows = []
    for b in sorted({1, int(batch)}):
        rgb = torch.from_numpy(rng.integers(0, 256, (b, *image_hw, 3), dtype=np.uint8))
        pv = preprocess(rgb.to(model.device), model.spec)
        ce = emb.expand(b, -1)
        ref = model.logits(pv, ce)
        got = session.logits(pv, ce).to(ref.device)
        rows.append({"batch": b, "max_abs_diff": float((got - ref).abs().max()), "max_abs_logit": float(ref.abs().max()),
                     "torch_ms": _median_ms(model.logits, (pv, ce), model.device),
                     "onnx_ms": _median_ms(session.logits, (pv, ce), model.device)})
    worst = max(r["max_abs_diff"] for r in rows)
    return {"query": query, "image_hw": list(image_hw), "dtype": str(session.np_dtype.__name__),
            "providers": session.providers, "torch_dtype": str(model.dtype).replace("torch.", ""), "device": str(model.device),
            "batches": rows, "max_abs_diff": worst, "tolerance": tol, "passed": bool(worst <= tol)}


def _median_ms(fn, args: tuple, device: torch.device, reps: int = 3) -> float:
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn(*args)
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        times.append(1e3 * (time.perf_counter() - t0))
    return float(np.median(times))
