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

Two engines run step 2: `CLIPSeg` (PyTorch; fp16 on CUDA, fp32 on CPU) and `clipseg_onnx.CLIPSegOnnx` (an
onnxruntime session of `export_onnx`'s model, dynamic batch; CUDA provider when asked for and present, else
CPU). Step 1 lives in `clipseg_preprocess`. On board, `CLIPSegBackend.score(frames)` is the semantic frame
`PolicyRuntime.observe` takes (it applies the same normaliser); closed-loop evaluation does exactly that.
"""

from __future__ import annotations

import hashlib
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from singer_core.errors import ConfigError, require
from singer_core.perception.clipseg_onnx import CHECKPOINT, CLIPSegOnnx, torch_dtype
from singer_core.perception.clipseg_preprocess import CLIPSegError, PixelSpec, preprocess
from singer_core.perception.colormap import NormalizerState, RunningNormalizer, heatmap
from singer_core.perception.params import SCORES, WEIGHTS_KEY, CLIPSegParams  # noqa: F401 - CLIPSegParams re-exported
from singer_core.render.base import RenderOutput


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


class CLIPSeg:
    """A checkpoint loaded for inference: the HF model (text tower for queries), its `PixelSpec`, and the
    `CLIPSegLogits` network on ``device`` in fp16 (CUDA) or fp32 (CPU) unless ``dtype`` says otherwise.
    Holds no per-rollout state."""

    def __init__(self, model: nn.Module, tokenizer: Any, spec: PixelSpec, device: str, digest: str = "",
                 dtype: str | None = None) -> None:
        self.device = torch.device(device)
        self.dtype = torch_dtype(dtype) if dtype else torch.float16 if self.device.type == "cuda" else torch.float32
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
