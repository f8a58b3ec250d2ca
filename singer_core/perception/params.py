"""The `perception` config group's dataclasses: `PerceptionParams` and its CLIPSeg section `CLIPSegParams`.

Their own module, light (no torch, no transformers), so configs compose and stage keys are computed without
loading a backend; the backends (`semantic_field.py`, `clipseg.py`) import them from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from singer_core.errors import ConfigError, require
from singer_core.perception.colormap import NORMALIZER_MODES

if TYPE_CHECKING:
    from singer_core.perception.colormap import RunningNormalizer

SCORES = ("logits", "sigmoid")
ENGINES = ("torch", "onnx")
ONNX_DTYPES = ("auto", "float32", "float16")
WEIGHTS_KEY = "perception.clipseg.weights"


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


PERCEPTION_BACKENDS = ("semantic_field", "clipseg")


@dataclass(frozen=True)
class PerceptionParams:
    """backend: semantic_field | clipseg; normalizer: running "max" (the paper) or "minmax" over a
    rollout; eps: floor of the normaliser's denominator; rate_hz: how often perception updates on
    board (the runtime loop); data_at_rate: data generation perceives at rate_hz too and holds the frame
    in between, as the runtime does (False: a fresh frame every control step); clipseg: the CLIPSeg
    section (conf/perception/clipseg.yaml; None for the semantic field)."""

    backend: str
    normalizer: str
    eps: float
    rate_hz: float
    clipseg: CLIPSegParams | None = None
    data_at_rate: bool = False

    def __post_init__(self) -> None:
        if self.backend not in PERCEPTION_BACKENDS:
            raise ConfigError(f"perception.backend must be one of {list(PERCEPTION_BACKENDS)}, got '{self.backend}'")
        if self.normalizer not in NORMALIZER_MODES:
            raise ConfigError(f"perception.normalizer must be one of {list(NORMALIZER_MODES)}, got '{self.normalizer}'")
        if not self.eps > 0:
            raise ConfigError(f"perception.eps must be > 0, got {self.eps}")
        if not self.rate_hz > 0:
            raise ConfigError(f"perception.rate_hz must be > 0, got {self.rate_hz}")
        if self.backend == "clipseg" and self.clipseg is None:
            raise ConfigError("perception.backend=clipseg needs the perception.clipseg section: select it with perception=clipseg")

    def normalizer_obj(self) -> RunningNormalizer:
        from singer_core.perception.colormap import RunningNormalizer

        return RunningNormalizer(mode=self.normalizer, eps=self.eps)
