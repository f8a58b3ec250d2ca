"""CLIPSeg perception backend: a transformers checkpoint from a local folder, batched torch or onnxruntime.

The paper conditions its policy on CLIPSeg logits of the rendered RGB image. This module loads
`CLIPSegForImageSegmentation` and its processor from ``perception.clipseg.weights`` (a copy of
CIDAS/clipseg-rd64-refined in Hugging Face layout) with ``local_files_only`` — nothing is downloaded —
and turns batches of frames into logits:

1. `preprocess`: what the processor does (8-bit image, resize to 352x352, rescale, mean/std), batched in torch
   on the model's device; the numbers come from the checkpoint's own processor config;
2. `CLIPSegLogits`: the model's image-segmentation forward with the text query's conditional embedding given
   (encoded once per query, so the batch dimension stays free), minus the work whose result that forward drops;
3. logits resized to the policy resolution, then the running normaliser and turbo shared with the
   semantic-field backend (`colormap.heatmap`), so the policy image is the same kind whichever backend made it.

Two engines run step 2: `CLIPSeg` (PyTorch; fp16 on CUDA, fp32 on CPU) and `CLIPSegOnnx` (an onnxruntime
session of `export_onnx`'s model: inputs pixel_values [B, 3, 352, 352] and conditional_embeddings [B, P],
output logits [B, 352, 352], dynamic B; CUDA provider when asked for and present, else CPU).
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from singer_core.errors import ConfigError, SingerError, require
from singer_core.perception.colormap import NormalizerState, RunningNormalizer, heatmap
from singer_core.render.base import RenderOutput

CHECKPOINT = "CIDAS/clipseg-rd64-refined"
SCORES = ("logits", "sigmoid")
ENGINES = ("torch", "onnx")
ONNX_DTYPES = ("auto", "float32", "float16")
INPUT_NAMES = ("pixel_values", "conditional_embeddings")
OUTPUT_NAME = "logits"
WEIGHTS_KEY = "perception.clipseg.weights"
_RESAMPLE = {2: "bilinear", 3: "bicubic"}  # PIL codes the processor config uses -> torch modes


class CLIPSegError(SingerError):
    """The CLIPSeg model cannot run or export as asked (bad shapes, failed parity)."""


@dataclass(unsafe_hash=True)  # not frozen: OmegaConf makes the Optional node of a frozen dataclass read-only,
class CLIPSegParams:           # so Hydra could not merge clipseg.yaml into it; the frozen PerceptionParams holds it
    """The `perception.clipseg` section (conf/perception/clipseg.yaml).

    weights: folder with the checkpoint in Hugging Face layout (config.json, model.safetensors or
        pytorch_model.bin, preprocessor_config.json, tokenizer files); relative to the working directory
    engine: "torch" (PyTorch) or "onnx" (onnxruntime session of the `singer perception export` model)
    onnx: where `singer perception export` writes the model and the onnx engine reads it
        ("" = <paths.artifacts>/perception/clipseg.onnx)
    onnx_dtype: "auto" (float16 with device=cuda, float32 on CPU), "float32" or "float16" (needs CUDA)
    score: what the normaliser sees: raw "logits" (the paper) or their "sigmoid" probability
    render_scale: RGB frames for CLIPSeg are rendered at this multiple of the policy resolution (same
        field of view; 5 x 128x72 is the 640x360 reference camera); logits come back at policy resolution
    batch_size: frames per model call (bounds GPU memory; larger batches use the GPU better)
    opset: ONNX opset of the export
    parity_batch: frames in the export's parity check (also run at batch 1, proving the batch is dynamic)
    parity_tol: largest |onnx - torch| logit accepted for a float32 export
    parity_tol_fp16: the same for a float16 export (compared with PyTorch fp16 on the GPU)
    """

    weights: str
    engine: str
    onnx: str
    onnx_dtype: str
    score: str
    render_scale: int
    batch_size: int
    opset: int
    parity_batch: int
    parity_tol: float
    parity_tol_fp16: float

    def __post_init__(self) -> None:
        require(self.engine in ENGINES, ConfigError,
                f"perception.clipseg.engine must be one of {list(ENGINES)}, got '{self.engine}'")
        require(self.onnx_dtype in ONNX_DTYPES, ConfigError,
                f"perception.clipseg.onnx_dtype must be one of {list(ONNX_DTYPES)}, got '{self.onnx_dtype}'")
        require(self.score in SCORES, ConfigError,
                f"perception.clipseg.score must be one of {list(SCORES)}, got '{self.score}'")
        require(self.render_scale >= 1, ConfigError, f"perception.clipseg.render_scale must be >= 1, got {self.render_scale}")
        require(self.batch_size >= 1 and self.parity_batch >= 1, ConfigError,
                f"perception.clipseg.batch_size and parity_batch must be >= 1, got {self.batch_size}, {self.parity_batch}")
        require(self.opset >= 14, ConfigError, f"perception.clipseg.opset must be >= 14 (attention export), got {self.opset}")
        require(self.parity_tol > 0 and self.parity_tol_fp16 > 0, ConfigError,
                f"perception.clipseg.parity_tol and parity_tol_fp16 must be > 0, got {self.parity_tol}, {self.parity_tol_fp16}")

    def export_dtype(self, device: str) -> str:
        """The ONNX model's float type for ``device`` ("auto": half on CUDA, where it is fast)."""
        if self.onnx_dtype == "auto":
            return "float16" if str(device).startswith("cuda") else "float32"
        return self.onnx_dtype


# --- the weights folder ----------------------------------------------------------------------------------
def how_to_get_weights(path: str | os.PathLike[str]) -> str:
    return (f"on a machine with internet access run `huggingface-cli download {CHECKPOINT} --local-dir {path}` "
            f"(or `hf download {CHECKPOINT} --local-dir {path}`), copy that folder here and set {WEIGHTS_KEY}=<folder>")


def check_weights(path: str | os.PathLike[str]) -> Path:
    """The checkpoint folder, or ConfigError naming the key, what is missing and how to get it."""
    p = Path(path).expanduser()
    if not str(path).strip():
        raise ConfigError(f"{WEIGHTS_KEY} is empty; {how_to_get_weights('models/clipseg-rd64-refined')}")
    if not p.is_dir():
        raise ConfigError(f"{WEIGHTS_KEY}: '{p.resolve()}' is not a folder; {how_to_get_weights(p)}")
    have = {f.name for f in p.iterdir()}
    wanted = {
        "config.json": ("config.json",),
        "model weights": ("model.safetensors", "pytorch_model.bin", "model.safetensors.index.json", "pytorch_model.bin.index.json"),
        "preprocessor_config.json": ("preprocessor_config.json", "processor_config.json"),
        "tokenizer (tokenizer.json or vocab.json + merges.txt)": ("tokenizer.json",),
    }
    missing = [name for name, options in wanted.items() if not have.intersection(options)]
    tok = "tokenizer (tokenizer.json or vocab.json + merges.txt)"
    if tok in missing and {"vocab.json", "merges.txt"} <= have:
        missing.remove(tok)
    if missing:
        raise ConfigError(f"{WEIGHTS_KEY}: '{p.resolve()}' is incomplete (missing {', '.join(missing)}); {how_to_get_weights(p)}")
    return p


def folder_digest(path: str | os.PathLike[str]) -> str:
    """sha256 over every file's relative name and bytes (hidden entries such as the hub's .cache/ skipped):
    the stage key follows the weights' content, not where they live."""
    root = Path(path)
    h = hashlib.sha256()
    for f in sorted(root.rglob("*")):
        rel = f.relative_to(root)
        if f.is_file() and not any(part.startswith(".") for part in rel.parts):
            h.update(str(rel.as_posix()).encode() + b"\0")
            with open(f, "rb") as fh:
                h.update(hashlib.file_digest(fh, "sha256").digest())
    return h.hexdigest()[:20]


def file_digest(path: str | os.PathLike[str]) -> str:
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()[:20]


# --- preprocessing -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PixelSpec:
    """The processor's image transform, read from the checkpoint (preprocessor_config.json).

    height, width: model input size (352 x 352 for CLIPSeg); resample: "bilinear" | "bicubic";
    rescale_factor: 1/255; mean, std: [3] per channel (the checkpoint's values, not hard-coded);
    backend: the processor's resize implementation, "pil" (transformers without torchvision) or "torchvision"
    """

    height: int
    width: int
    resample: str
    do_resize: bool
    do_rescale: bool
    rescale_factor: float
    do_normalize: bool
    mean: tuple[float, float, float]
    std: tuple[float, float, float]
    backend: str = "pil"

    @classmethod
    def from_image_processor(cls, ip: Any) -> PixelSpec:
        size = ip.size if isinstance(ip.size, dict) else dict(ip.size)
        h, w = size.get("height"), size.get("width")
        resample = int(ip.resample)
        if not h or not w or resample not in _RESAMPLE or getattr(ip, "do_center_crop", False):
            raise ConfigError(f"{WEIGHTS_KEY}: the processor config is not CLIPSeg's (size={size}, resample={resample}, "
                              f"center crop={getattr(ip, 'do_center_crop', False)}); {how_to_get_weights('<folder>')}")
        fast = getattr(ip, "backend", "") == "torchvision" or type(ip).__name__.endswith("Fast")
        mean, std = np.broadcast_to(ip.image_mean, 3), np.broadcast_to(ip.image_std, 3)
        return cls(int(h), int(w), _RESAMPLE[resample], bool(ip.do_resize), bool(ip.do_rescale), float(ip.rescale_factor),
                   bool(ip.do_normalize), tuple(float(v) for v in mean), tuple(float(v) for v in std),
                   "torchvision" if fast else "pil")

    @classmethod
    def from_dict(cls, d: dict) -> PixelSpec:
        return cls(**{**d, "mean": tuple(d["mean"]), "std": tuple(d["std"])})


_PIL_BITS = 22  # Pillow's fixed-point precision for 8-bit resampling (PRECISION_BITS = 32 - 8 - 2)


def _pil_filter(name: str, x: np.ndarray) -> np.ndarray:
    """Pillow's bilinear (support 1) or bicubic (a = -0.5, support 2) kernel."""
    x = np.abs(x)
    if name == "bilinear":
        return np.clip(1.0 - x, 0.0, None)
    a = -0.5
    return np.where(x < 1.0, ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0,
                    np.where(x < 2.0, (((x - 5.0) * x + 8.0) * x - 4.0) * a, 0.0))


def pil_taps(n_in: int, n_out: int, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Pillow's resampling taps (Resample.c: precompute_coeffs + normalize_coeffs_8bpc): for each output pixel,
    index [n_out, K] int64 of its input pixels and weight [n_out, K] float64 holding the integer fixed-point
    coefficient (0 beyond the filter's bounds), so float64 sums reproduce Pillow's integer sums exactly."""
    support = {"bilinear": 1.0, "bicubic": 2.0}[name]
    scale = n_in / n_out
    fs = max(scale, 1.0)
    k = int(np.ceil(support * fs)) * 2 + 1
    center = (np.arange(n_out) + 0.5) * scale
    lo = np.maximum(np.trunc(center - support * fs + 0.5), 0).astype(np.int64)
    hi = np.minimum(np.trunc(center + support * fs + 0.5), n_in).astype(np.int64)
    idx = lo[:, None] + np.arange(k)[None, :]
    inside = idx < hi[:, None]
    w = np.where(inside, _pil_filter(name, (idx - center[:, None] + 0.5) / fs), 0.0)
    total = w.sum(axis=1, keepdims=True)
    w = np.where(total != 0.0, w / np.where(total != 0.0, total, 1.0), w)
    w = np.where(w < 0, np.trunc(-0.5 + w * (1 << _PIL_BITS)), np.trunc(0.5 + w * (1 << _PIL_BITS)))
    return np.minimum(idx, n_in - 1), w


def _pil_pass(x: torch.Tensor, n_out: int, name: str) -> torch.Tensor:
    """Resample the last axis of x (float64 8-bit levels) to n_out, rounded and clipped to 8 bits like Pillow."""
    idx, w = pil_taps(x.shape[-1], n_out, name)
    idx_t, w_t = torch.from_numpy(idx).to(x.device), torch.from_numpy(w).to(x.device)
    acc = torch.full((*x.shape[:-1], n_out), float(1 << (_PIL_BITS - 1)), dtype=torch.float64, device=x.device)
    for j in range(idx.shape[1]):  # K taps (3-5 for CLIPSeg's sizes): K gathers instead of a dense matrix
        acc += x[..., idx_t[:, j]] * w_t[:, j]
    return torch.floor(acc / float(1 << _PIL_BITS)).clamp(0.0, 255.0)


def _pil_resize(x: torch.Tensor, height: int, width: int, name: str) -> torch.Tensor:
    """x [B, C, h, w] float64 8-bit levels -> [B, C, height, width], bit-exact with PIL's Image.resize:
    two separable fixed-point passes, each rounded and clipped to 8 bits, the pass with the smaller
    intermediate image first (as Pillow orders them)."""
    h, w = x.shape[-2:]
    passes = ["h", "v"] if h * width <= height * w else ["v", "h"]
    for p in passes:
        if p == "h" and w != width:
            x = _pil_pass(x, width, name)
        elif p == "v" and h != height:
            x = _pil_pass(x.transpose(-1, -2), height, name).transpose(-1, -2)
    return x


def preprocess(rgb: torch.Tensor, spec: PixelSpec) -> torch.Tensor:
    """rgb [B, H, W, 3] uint8, or float in [0, 1] (quantised to 8 bits, as a saved frame) -> pixel_values
    [B, 3, spec.height, spec.width] float32 on rgb's device.

    The processor resizes each 8-bit image with PIL and gets 8-bit pixels back, then rescales and
    normalises. Here the same fixed-point arithmetic runs as two matrix products over the whole batch
    (bit-exact with PIL); for a torchvision-backed processor, antialiased interpolation and rounding.
    """
    require(rgb.ndim == 4 and rgb.shape[-1] == 3, CLIPSegError, f"preprocess expects rgb [B, H, W, 3], got {tuple(rgb.shape)}")
    x = rgb.to(torch.float64) if rgb.dtype == torch.uint8 else torch.floor(rgb.to(torch.float64).clamp(0.0, 1.0) * 255.0 + 0.5)
    x = x.permute(0, 3, 1, 2)
    if spec.do_resize and tuple(x.shape[-2:]) != (spec.height, spec.width):
        if spec.backend == "pil":
            x = _pil_resize(x, spec.height, spec.width, spec.resample)
        else:
            x = F.interpolate(x, size=(spec.height, spec.width), mode=spec.resample, align_corners=False, antialias=True)
            x = x.round().clamp(0.0, 255.0)
    x = x.to(torch.float32)
    if spec.do_rescale:
        x = x * spec.rescale_factor
    if spec.do_normalize:
        mean = torch.tensor(spec.mean, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
        std = torch.tensor(spec.std, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
        x = (x - mean) / std
    return x.contiguous()


# --- the network -------------------------------------------------------------------------------------------
class CLIPSegLogits(nn.Module):
    """pixel_values [B, 3, h, w], conditional_embeddings [B, P] -> logits [B, h, w]; shares the model's weights.

    The same arithmetic as `CLIPSegForImageSegmentation.forward(pixel_values, conditional_embeddings)`
    (a test holds them together) without what that forward computes and drops: the vision layers after the
    last extracted one (2 of 12 for rd64-refined) and the pooled CLIP head, and with the position
    embedding interpolated to h x w once here instead of on every call. Export-friendly: no Python
    branches on the batch size.
    """

    def __init__(self, model: nn.Module, height: int, width: int) -> None:
        super().__init__()
        cfg = model.config
        vision = model.clip.vision_model
        emb = vision.embeddings
        patch = int(cfg.vision_config.patch_size)
        if height != width or height % patch:
            raise CLIPSegError(f"CLIPSeg needs a square input that is a multiple of the patch size {patch}, got {height}x{width}")
        self.grid = height // patch
        self.patch_embedding = emb.patch_embedding
        self.class_embedding = emb.class_embedding
        with torch.no_grad():
            probe = emb.position_embedding.weight.new_zeros(1, 1 + self.grid * self.grid, emb.embed_dim)
            pos = emb.interpolate_pos_encoding(probe, height, width)
        self.register_buffer("position_embedding", pos.detach().clone(), persistent=False)
        self.pre_layrnorm = vision.pre_layrnorm
        self.extract = tuple(int(i) for i in cfg.extract_layers)
        self.layers = nn.ModuleList(list(vision.encoder.layers)[: max(self.extract) + 1])
        dec = model.decoder
        self.conditional_layer = int(dec.conditional_layer)
        self.film_mul, self.film_add = dec.film_mul, dec.film_add
        self.reduces, self.decoder_layers = dec.reduces, dec.layers
        self.transposed_convolution = dec.transposed_convolution

    def forward(self, pixel_values: torch.Tensor, conditional_embeddings: torch.Tensor) -> torch.Tensor:
        b = pixel_values.shape[0]
        x = self.patch_embedding(pixel_values.to(self.patch_embedding.weight.dtype)).flatten(2).transpose(1, 2)
        x = torch.cat([self.class_embedding.to(x.dtype).expand(b, 1, -1), x], dim=1) + self.position_embedding
        x = self.pre_layrnorm(x)
        activations = []
        for i, layer in enumerate(self.layers):
            x = layer(x, None)
            if i in self.extract:
                activations.append(x)
        cond = conditional_embeddings.to(x.dtype)
        out = None
        for i, (act, layer, reduce) in enumerate(zip(activations[::-1], self.decoder_layers, self.reduces)):
            out = reduce(act) if out is None else reduce(act) + out
            if i == self.conditional_layer:  # FiLM: the query scales and shifts every token's features
                out = self.film_mul(cond)[:, None, :] * out + self.film_add(cond)[:, None, :]
            out = layer(out, None)
        out = out[:, 1:, :].transpose(1, 2).reshape(b, -1, self.grid, self.grid)
        return self.transposed_convolution(out)[:, 0]


def _torch_dtype(name: str) -> torch.dtype:
    return {"float32": torch.float32, "float16": torch.float16}[name]


class CLIPSeg:
    """A checkpoint loaded for inference: the HF model (text tower for queries), its `PixelSpec`, and the
    `CLIPSegLogits` network on ``device`` in fp16 (CUDA) or fp32 (CPU) unless ``dtype`` says otherwise.
    Holds no per-rollout state."""

    def __init__(self, model: nn.Module, tokenizer: Any, spec: PixelSpec, device: str, digest: str = "",
                 dtype: str | None = None) -> None:
        self.device = torch.device(device)
        self.dtype = _torch_dtype(dtype) if dtype else torch.float16 if self.device.type == "cuda" else torch.float32
        self.model = model.to(self.device, self.dtype).eval()
        self.tokenizer = tokenizer
        self.spec = spec
        self.digest = digest
        self.net = CLIPSegLogits(self.model, spec.height, spec.width).eval()
        self.projection_dim = int(model.config.projection_dim)

    @torch.inference_mode()
    def encode_query(self, query: str) -> torch.Tensor:
        """query text -> conditional embedding [1, P] (float32), computed once per query and reused per frame."""
        tok = self.tokenizer([query], padding=True, return_tensors="pt")
        ids = tok["input_ids"].to(self.device)
        mask = tok["attention_mask"].to(self.device)
        emb = self.model.get_conditional_embeddings(batch_size=1, input_ids=ids, attention_mask=mask)
        return emb.to(torch.float32)

    @torch.inference_mode()
    def logits(self, pixel_values: torch.Tensor, conditional_embeddings: torch.Tensor) -> torch.Tensor:
        """pixel_values [B, 3, h, w], conditional_embeddings [B, P] -> logits [B, h, w] float32 on self.device."""
        pv = pixel_values.to(self.device, self.dtype)
        return self.net(pv, conditional_embeddings.to(self.device, self.dtype)).to(torch.float32)


def load_clipseg(weights: str | os.PathLike[str], device: str = "cpu", digest: str = "", dtype: str | None = None) -> CLIPSeg:
    """Load model and processor from the local folder only (``local_files_only``; no hub access).

    A missing or incomplete folder fails here, before any work, with the config key and how to get it.
    digest: the folder's `folder_digest` when the caller has it (recorded in exports, checked against them);
    dtype: "float32" | "float16" to override the device's default (fp16 on CUDA, fp32 on CPU).
    """
    path = check_weights(weights)
    from transformers import CLIPSegForImageSegmentation, CLIPSegProcessor

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            processor = CLIPSegProcessor.from_pretrained(str(path), local_files_only=True)
            model = CLIPSegForImageSegmentation.from_pretrained(str(path), local_files_only=True, attn_implementation="sdpa")
    except Exception as e:  # a bad user folder surfaces as many types (OSError, SafetensorError, ValueError, ...)
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ConfigError(f"{WEIGHTS_KEY}: cannot load CLIPSeg from '{path.resolve()}' ({first}); "
                          f"{how_to_get_weights(path)}") from e
    if str(device).startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError("device=cuda but torch sees no CUDA device; use device=cpu or install a CUDA build of torch")
    spec = PixelSpec.from_image_processor(processor.image_processor)
    return CLIPSeg(model, processor.tokenizer, spec, device, digest, dtype)


# --- ONNX export and the onnxruntime engine ----------------------------------------------------------------
def export_onnx(model: CLIPSeg, path: str | os.PathLike[str], dtype: str = "float32", opset: int = 17) -> Path:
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
    tdt = _torch_dtype(dtype)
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


def onnx_providers(device: str) -> list[str]:
    """CUDA execution provider when ``device`` is cuda and this onnxruntime build has it; else CPU."""
    import onnxruntime as ort

    if str(device).startswith("cuda") and "CUDAExecutionProvider" in ort.get_available_providers():
        return ["CUDAExecutionProvider", "CPUExecutionProvider"]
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
        self.device = torch.device("cuda" if self.providers[0] == "CUDAExecutionProvider" else "cpu")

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


def onnx_parity(model: CLIPSeg, session: CLIPSegOnnx, query: str, batch: int, image_hw: tuple[int, int], seed: int,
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


# --- the backend ---------------------------------------------------------------------------------------------
class CLIPSegBackend:
    """PerceptionBackend over RGB frames: CLIPSeg logits of the query -> shared normaliser -> turbo.

    engine: `CLIPSeg` or `CLIPSegOnnx`; embedding: [1, P] the query's conditional embedding;
    out_hw: policy resolution (H, W) the logits are resized to; score: "logits" or "sigmoid".
    """

    inputs = "rgb"  # what `perceive_sequences` must render for this backend

    def __init__(self, engine: CLIPSeg | CLIPSegOnnx, embedding: torch.Tensor, normalizer: RunningNormalizer,
                 out_hw: tuple[int, int], score: str = "logits", batch_size: int = 64) -> None:
        require(score in SCORES, ConfigError, f"perception.clipseg.score must be one of {list(SCORES)}, got '{score}'")
        self.engine = engine
        self.embedding = embedding.reshape(1, -1).to(torch.float32)
        self.out_hw = (int(out_hw[0]), int(out_hw[1]))
        self.score_kind = score
        self.batch_size = int(batch_size)
        self._norm = normalizer

    def reset(self, batch: int) -> NormalizerState:
        return self._norm.initialize_state(batch)

    @torch.inference_mode()
    def score(self, frames: RenderOutput) -> np.ndarray:
        """frames.rgb [B, h, w, 3] in [0, 1] -> semantic score [B, H, W] float32 at the policy resolution."""
        rgb = frames.rgb
        out = np.empty((rgb.shape[0], *self.out_hw), np.float32)
        for a in range(0, rgb.shape[0], self.batch_size):
            chunk = rgb[a: a + self.batch_size]
            pv = preprocess(chunk.to(self.engine.device), self.engine.spec)
            logits = self.engine.logits(pv, self.embedding.expand(chunk.shape[0], -1))
            s = F.interpolate(logits[:, None], size=self.out_hw, mode="bilinear", align_corners=False, antialias=True)[:, 0]
            out[a: a + chunk.shape[0]] = (s.sigmoid() if self.score_kind == "sigmoid" else s).cpu().numpy()
        return out

    def colorize(self, state: NormalizerState, raw: np.ndarray) -> tuple[NormalizerState, np.ndarray]:
        return heatmap(self._norm, state, raw)

    def perceive(self, state: NormalizerState, frames: RenderOutput) -> tuple[NormalizerState, np.ndarray, np.ndarray]:
        """frames (rgb [B, h, w, 3]) -> (state, images [B, 3, H, W] uint8, semantic [B, H, W] float32 score)."""
        raw = self.score(frames)
        state, images = self.colorize(state, raw)
        return state, images, raw


def make_engine(params: CLIPSegParams, model: CLIPSeg, onnx_path: str | os.PathLike[str] | None,
                device: str) -> CLIPSeg | CLIPSegOnnx:
    """The engine ``params.engine`` names: the loaded torch model, or an onnxruntime session of the export."""
    if params.engine == "torch":
        return model
    session = CLIPSegOnnx(onnx_path or params.onnx, device)
    if model.digest and session.digest and model.digest != session.digest:
        raise ConfigError(f"perception.clipseg.onnx was exported from other weights (digest {session.digest}, weights "
                          f"{model.digest}); re-run `singer perception export`")
    return session
