"""Semantic score -> turbo heatmap, and the per-rollout running normaliser in front of it.

The policy sees the semantic score as a turbo-coloured image (the SINGER paper's perception
input). Raw scores are not in [0, 1] and their range depends on the query, so each rollout scales
every frame against the range seen so far in that rollout ("normalised against the highest seen so
far in the flight"): early frames of a flight that has not yet seen its target stay dim instead of
being stretched to full red.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from singer_core.errors import ConfigError, SingerError

NORMALIZER_MODES = ("max", "minmax")


def turbo_lut() -> np.ndarray:
    """[256, 3] uint8 RGB: OpenCV's COLORMAP_TURBO table (for torch/ONNX code that gathers by index)."""
    import cv2  # imported here: torch-only machines (the CLIPSeg benchmark) import this package without OpenCV

    ramp = np.arange(256, dtype=np.uint8).reshape(1, 256)
    return np.ascontiguousarray(cv2.applyColorMap(ramp, cv2.COLORMAP_TURBO)[0, :, ::-1])


def turbo(x: np.ndarray) -> np.ndarray:
    """x: [..., H, W] float in [0, 1] -> [..., H, W, 3] uint8 RGB turbo colours.

    Values are clipped to [0, 1] and quantised to 256 levels; NaN maps to 0 (dark blue), like
    "no semantic evidence". OpenCV returns BGR, flipped here to RGB.
    """
    import cv2

    x = np.asarray(x)
    if x.ndim < 2:
        raise SingerError(f"turbo expects an array [..., H, W], got shape {x.shape}")
    if not np.issubdtype(x.dtype, np.floating):
        x = x.astype(np.float32)
    level = np.rint(np.clip(np.nan_to_num(x, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0) * 255.0).astype(np.uint8)
    h, w = x.shape[-2:]
    if level.size == 0:
        return np.zeros((*x.shape, 3), dtype=np.uint8)
    # One OpenCV call on the batch stacked along rows: the map is per pixel, so stacking is exact.
    bgr = cv2.applyColorMap(np.ascontiguousarray(level.reshape(-1, w)), cv2.COLORMAP_TURBO)
    return np.ascontiguousarray(bgr[..., ::-1]).reshape(*x.shape[:-2], h, w, 3)


@dataclass(frozen=True)
class NormalizerState:
    """Running range of one batch of rollouts.

    lo, hi: [B] float64 smallest and largest finite score seen so far in each rollout
        (+inf / -inf before the first frame)
    """

    lo: np.ndarray
    hi: np.ndarray

    @property
    def batch(self) -> int:
        return int(self.hi.shape[0])


@dataclass(frozen=True)
class RunningNormalizer:
    """Scale each frame into [0, 1] against the range seen so far in its rollout.

    mode: "max" divides by the running maximum (scores <= 0 map to 0): the paper's choice, which
        keeps "how strong is the best evidence so far" comparable across a flight;
        "minmax" maps [running min, running max] onto [0, 1]
    eps: floor of the denominator, so a flat or all-zero start gives 0 rather than NaN

    State is explicit: ``initialize_state(batch)`` at rollout start, then
    ``state, y = normalize(state, x)`` per frame (pure: the input state is not modified).
    """

    mode: str = "max"
    eps: float = 1e-6

    def __post_init__(self) -> None:
        if self.mode not in NORMALIZER_MODES:
            raise ConfigError(f"perception.normalizer.mode must be one of {list(NORMALIZER_MODES)}, got '{self.mode}'")
        if not self.eps > 0.0:
            raise ConfigError(f"perception.normalizer.eps must be > 0, got {self.eps}")

    def initialize_state(self, batch: int) -> NormalizerState:
        """Empty range for ``batch`` rollouts."""
        if batch < 0:
            raise SingerError(f"RunningNormalizer.initialize_state: batch must be >= 0, got {batch}")
        return NormalizerState(lo=np.full(batch, np.inf), hi=np.full(batch, -np.inf))

    def reset(self, state: NormalizerState, done: np.ndarray) -> NormalizerState:
        """Forget the range of rollouts where done [B] bool is True (a new flight starts there)."""
        done = np.asarray(done, dtype=bool).reshape(-1)
        if done.shape[0] != state.batch:
            raise SingerError(f"RunningNormalizer.reset: done has {done.shape[0]} entries, state has {state.batch}")
        return NormalizerState(lo=np.where(done, np.inf, state.lo), hi=np.where(done, -np.inf, state.hi))

    def normalize(self, state: NormalizerState, x: np.ndarray) -> tuple[NormalizerState, np.ndarray]:
        """x: [B, H, W] scores -> (new state, y [B, H, W] float32 in [0, 1]; NaN stays NaN)."""
        x = np.asarray(x, dtype=np.float32)
        if x.ndim != 3 or x.shape[0] != state.batch:
            raise SingerError(f"RunningNormalizer.normalize expects x [B={state.batch}, H, W], got shape {x.shape}")
        finite = np.isfinite(x)
        frame_hi = np.where(finite, x, -np.inf).reshape(x.shape[0], -1).max(axis=1, initial=-np.inf)
        frame_lo = np.where(finite, x, np.inf).reshape(x.shape[0], -1).min(axis=1, initial=np.inf)
        new = NormalizerState(lo=np.minimum(state.lo, frame_lo), hi=np.maximum(state.hi, frame_hi))
        seen = np.isfinite(new.hi)[:, None, None]
        if self.mode == "max":
            denom = np.maximum(np.where(np.isfinite(new.hi), new.hi, 0.0), self.eps)[:, None, None]
            y = x / denom
        else:
            lo = np.where(np.isfinite(new.lo), new.lo, 0.0)[:, None, None]
            span = np.maximum(np.where(np.isfinite(new.hi), new.hi, 0.0)[:, None, None] - lo, self.eps)
            y = (x - lo) / span
        y = np.where(seen, np.clip(y, 0.0, 1.0), 0.0)
        y = np.where(np.isnan(x), np.nan, y)
        return new, y.astype(np.float32)


def heatmap(norm: RunningNormalizer, state: NormalizerState, raw: np.ndarray) -> tuple[NormalizerState, np.ndarray]:
    """raw [B, H, W] semantic scores -> (new state, images [B, 3, H, W] uint8 RGB turbo).

    The one path from a backend's score to the policy image (semantic field and CLIPSeg alike), so the
    policy sees the same kind of image whichever backend made it.
    """
    state, scaled = norm.normalize(state, raw)
    return state, np.ascontiguousarray(turbo(scaled).transpose(0, 3, 1, 2))
