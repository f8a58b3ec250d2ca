"""The default perception backend: the query's semantic similarity rendered as a splat channel.

Each Gaussian carries the cosine between the query and its object's label embedding
(`semantics.gaussian_similarity`); the renderer splats it like a colour, the running normaliser
scales each rollout's frames against the range seen so far, and turbo turns the score into the
3-channel image the policy sees — the same kind of image the CLIPSeg backend produces.
"""

from __future__ import annotations

import numpy as np
import torch

from singer_core.errors import ConfigError
from singer_core.perception.colormap import NormalizerState, heatmap
from singer_core.perception.params import PERCEPTION_BACKENDS, PerceptionParams  # noqa: F401 - re-exported
from singer_core.render.base import RenderOutput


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
