"""Perception: what the policy sees (turbo heatmap of a semantic score) and the backend protocol.

Backends (the rendered semantic field, CLIPSeg) are swappable behind ``PerceptionBackend``, chosen
in one factory (`singer_core.perception.factory.make_backend`). Submodules import lazily: CLIPSeg
pulls in transformers only when it is used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from singer_core.perception.colormap import (
    NORMALIZER_MODES,
    NormalizerState,
    RunningNormalizer,
    heatmap,
    turbo,
    turbo_lut,
)

if TYPE_CHECKING:
    from singer_core.render.base import RenderOutput  # torch: only for the annotations


class PerceptionBackend(Protocol):
    """Turn rendered frames into the policy's images, with explicit per-rollout state.

    The state (e.g. a ``NormalizerState``) belongs to the caller: ``reset`` makes it at rollout
    start and ``perceive`` returns the updated one, so a backend object holds no rollout data.
    ``perceive`` is ``colorize(state, score(frames))``: scoring is stateless, so batched callers
    (`factory.perceive_sequences`) score every frame of many rollouts in one call, then colour them
    in time order. Concrete backends also say which frames they need (``inputs``: "channels" | "rgb").
    """

    def reset(self, batch: int) -> Any:
        """State for ``batch`` fresh rollouts."""
        ...

    def score(self, frames: RenderOutput) -> np.ndarray:
        """frames for B cameras -> raw semantic score [B, H, W] float32 at the policy resolution."""
        ...

    def colorize(self, state: Any, raw: np.ndarray) -> tuple[Any, np.ndarray]:
        """raw [B, H, W] -> (new state, images [B, 3, H, W] uint8 RGB): `colormap.heatmap` for both backends."""
        ...

    def perceive(self, state: Any, frames: RenderOutput) -> tuple[Any, np.ndarray, np.ndarray]:
        """frames for B cameras -> (new state, images [B, 3, H, W] uint8 RGB, semantic [B, H, W] float32)."""
        ...


__all__ = [
    "NORMALIZER_MODES",
    "NormalizerState",
    "PerceptionBackend",
    "RunningNormalizer",
    "heatmap",
    "turbo",
    "turbo_lut",
]
