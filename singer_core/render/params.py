"""`RenderParams`: the numbers both splatting backends share (config group `render`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from singer_core.errors import ConfigError

BACKENDS = ("torch", "gsplat")
CPU_COMPOSITORS = ("numba", "torch")

# gsplat 1.5 hard-codes these in its rasteriser (RasterizeToPixels3DGSFwd.cu, Common.h); the gsplat
# backend refuses other values rather than silently ignoring them.
GSPLAT_ALPHA_MIN = 1.0 / 255.0
GSPLAT_ALPHA_MAX = 0.999
GSPLAT_TRANSMITTANCE_MIN = 1e-4


@dataclass(frozen=True)
class RenderParams:
    """Splatting parameters.

    backend: "torch" (own EWA splatting, CPU or CUDA) or "gsplat" (CUDA only)
    tile_size: tile edge in pixels for binning Gaussians (gsplat is tested with 16 only; the torch backend
        is fastest on small CPU images with 4)
    eps2d: low-pass added to the diagonal of every 2D covariance (pixels^2), as 3DGS/gsplat (0.3)
    alpha_min: a Gaussian whose alpha at a pixel is below this is skipped there (1/255)
    alpha_max: per-Gaussian alpha is clamped to this (gsplat 1.5 uses 0.999, INRIA 3DGS 0.99)
    transmittance_min: a pixel stops compositing before its transmittance would fall to this (1e-4)
    radius_sigma: largest footprint half-extent in standard deviations; the torch backend also
        shrinks it per Gaussian to where opacity * exp(-r^2/2) reaches alpha_min, like gsplat
        (3.33 = sqrt(2 ln 255), so opaque Gaussians are never cut where they are still visible)
    near_plane: Gaussians whose centre is nearer than this camera-z depth (metres) are culled; the
        effective plane is max(camera.near, near_plane)
    background: [3] rgb composited behind the splats (not behind depth or channels)
    max_batch: poses rendered per internal chunk; bigger batches are split, bounding peak memory
    cpu_compositor: how the torch backend projects, bins and composites on CPU: "numba" (one loop per camera
        for the projection, a counting sort for the binning, a per-pixel loop that stops each pixel once opaque;
        singer_core/render/cpu_project.py, cpu_composite.py) or "torch" (the vectorised reference they are
        tested against, also what runs on CUDA)
    """

    backend: str = "torch"
    tile_size: int = 4
    eps2d: float = 0.3
    alpha_min: float = GSPLAT_ALPHA_MIN
    alpha_max: float = GSPLAT_ALPHA_MAX
    transmittance_min: float = GSPLAT_TRANSMITTANCE_MIN
    radius_sigma: float = 3.33
    near_plane: float = 0.05
    background: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    max_batch: int = 16
    cpu_compositor: str = "numba"

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ConfigError(f"render.backend must be one of {list(BACKENDS)}, got '{self.backend}'")
        if not 1 <= self.tile_size <= 64:
            raise ConfigError(f"render.tile_size must be in 1..64 pixels, got {self.tile_size}")
        if not (math.isfinite(self.eps2d) and self.eps2d >= 0.0):
            raise ConfigError(f"render.eps2d must be >= 0, got {self.eps2d}")
        if not 0.0 < self.alpha_min < self.alpha_max < 1.0:
            raise ConfigError(
                f"render.alpha_min/alpha_max must satisfy 0 < alpha_min < alpha_max < 1, "
                f"got {self.alpha_min}, {self.alpha_max}"
            )  # fmt: skip
        if not 0.0 < self.transmittance_min < 1.0:
            raise ConfigError(f"render.transmittance_min must be in (0, 1), got {self.transmittance_min}")
        if not 1.0 <= self.radius_sigma <= 6.0:
            raise ConfigError(f"render.radius_sigma must be in [1, 6] standard deviations, got {self.radius_sigma}")
        if not self.near_plane > 0.0:
            raise ConfigError(f"render.near_plane must be > 0 metres, got {self.near_plane}")
        if len(self.background) != 3 or not all(0.0 <= float(c) <= 1.0 for c in self.background):
            raise ConfigError(f"render.background must be 3 values in [0, 1], got {list(self.background)}")
        if self.max_batch < 1:
            raise ConfigError(f"render.max_batch must be >= 1, got {self.max_batch}")
        if self.cpu_compositor not in CPU_COMPOSITORS:
            valid = list(CPU_COMPOSITORS)
            raise ConfigError(f"render.cpu_compositor must be one of {valid}, got '{self.cpu_compositor}'")
