"""The default perception backend: the query's semantic similarity rendered as a splat channel.

Each Gaussian carries the cosine between the query and its object's label embedding
(`semantics.gaussian_similarity`); the renderer splats it like a colour, the running normaliser
scales each rollout's frames against the range seen so far, and turbo turns the score into the
3-channel image the policy sees — the same kind of image the CLIPSeg backend produces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from singer_core.errors import ConfigError
from singer_core.perception.clipseg import CLIPSegParams
from singer_core.perception.colormap import NORMALIZER_MODES, NormalizerState, RunningNormalizer, heatmap
from singer_core.render.base import RenderOutput

PERCEPTION_BACKENDS = ("semantic_field", "clipseg")


@dataclass(frozen=True)
class PerceptionParams:
    """backend: semantic_field | clipseg; normalizer: running "max" (the paper) or "minmax" over a
    rollout; eps: floor of the normaliser's denominator; rate_hz: how often perception updates on
    board (the runtime loop; data generation perceives every control step); clipseg: the CLIPSeg
    section (conf/perception/clipseg.yaml; None for the semantic field)."""

    backend: str
    normalizer: str
    eps: float
    rate_hz: float
    clipseg: CLIPSegParams | None = None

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
        return RunningNormalizer(mode=self.normalizer, eps=self.eps)


class SemanticFieldBackend:
    """PerceptionBackend over frames whose channel 0 is the splatted query similarity."""

    inputs = "channels"  # what `perceive_sequences` must render for this backend

    def __init__(self, params: PerceptionParams, channel: int = 0) -> None:
        self.params = params
        self.channel = channel
        self._norm = params.normalizer_obj()

    def reset(self, batch: int) -> NormalizerState:
        return self._norm.initialize_state(batch)

    def score(self, frames: RenderOutput) -> np.ndarray:
        """frames.channels [B, H, W, C] -> raw similarity [B, H, W] float32."""
        if frames.channels is None:
            raise ConfigError("the semantic_field backend needs the similarity channel rendered (channels=None given)")
        return frames.channels[..., self.channel].detach().to("cpu", torch.float32).numpy()

    def colorize(self, state: NormalizerState, raw: np.ndarray) -> tuple[NormalizerState, np.ndarray]:
        return heatmap(self._norm, state, raw)

    def perceive(self, state: NormalizerState, frames: RenderOutput) -> tuple[NormalizerState, np.ndarray, np.ndarray]:
        """frames.channels [B, H, W, C] -> (state, images [B, 3, H, W] uint8, semantic [B, H, W] float32 raw)."""
        raw = self.score(frames)
        state, images = self.colorize(state, raw)
        return state, images, raw
