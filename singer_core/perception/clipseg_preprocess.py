"""CLIPSeg's image preprocessing in torch, batched on the model's device and exact to the processor.

`CLIPSegProcessor` (a ViT image processor) resizes each 8-bit image to 352x352 with PIL, gets 8-bit
pixels back, rescales by 1/255 and normalises with the checkpoint's mean/std. `preprocess` does the same
for a whole batch of frames: Pillow's fixed-point separable resampling as K gathers per pass (bit-exact),
then the same float32 arithmetic. The numbers come from the checkpoint (`PixelSpec.from_image_processor`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from singer_core.errors import ConfigError, SingerError, require

_RESAMPLE = {2: "bilinear", 3: "bicubic"}  # PIL codes the processor config uses -> torch modes


class CLIPSegError(SingerError):
    """The CLIPSeg model cannot run or export as asked (bad shapes, failed parity)."""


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
            raise ConfigError(f"perception.clipseg.weights: the processor config is not CLIPSeg's (size={size}, "
                              f"resample={resample}, center crop={getattr(ip, 'do_center_crop', False)}); use a copy of "
                              "CIDAS/clipseg-rd64-refined")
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
