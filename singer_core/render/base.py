"""The `Renderer` protocol shared by the torch (CPU/CUDA) and gsplat (CUDA) backends."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import torch


@dataclass
class RenderOutput:
    """Batched render results, all torch tensors on the renderer's device.

    rgb: [B, H, W, 3] float32 in [0, 1]
    depth: [B, H, W] float32 expected depth along the camera z axis (metres), normalised by alpha
        (0 where alpha is ~0)
    alpha: [B, H, W] float32 accumulated opacity in [0, 1]
    channels: [B, H, W, C] float32 per-Gaussian scalar channels splatted like colour (e.g. the
        semantic similarity), or None when none were asked for
    rgb, depth and alpha are None when the renderer was asked for the channels only (`channels_only`).
    """

    rgb: torch.Tensor | None
    depth: torch.Tensor | None
    alpha: torch.Tensor | None
    channels: torch.Tensor | None = None


class Renderer(Protocol):
    """Splat a fixed GaussianScene from a batch of camera poses."""

    def render(self, world_from_camera: torch.Tensor, channels: torch.Tensor | None = None,
               channels_only: bool = False) -> RenderOutput:
        """world_from_camera: [B, 4, 4]; channels: [N, C] per-Gaussian values or None; channels_only: the caller
        reads only `channels` (a backend may then skip rgb, depth and alpha and return None for them)."""
        ...
