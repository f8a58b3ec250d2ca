"""`GsplatRenderer`: the same `Renderer` contract on gsplat's CUDA rasteriser (gsplat >= 1.4, tested on 1.5.3).

gsplat conventions handled here: quaternions are wxyz (the scene stores xyzw), cameras are given as
world-to-camera `viewmats` (the inverse of our world_from_camera) and pinhole `Ks`; colour is
``clamp_min(SH + 0.5, 0)``; "RGB+ED" appends the alpha-normalised expected depth as the last channel;
extra per-Gaussian channels ride along as N-D colours with a zero background. gsplat hard-codes
alpha_min = 1/255, alpha_max = 0.999 and transmittance_min = 1e-4, so other values are refused.
gsplat is imported lazily: CPU-only machines never load it.
"""

from __future__ import annotations

import numpy as np
import torch

from singer_core.errors import RenderError
from singer_core.render.base import RenderOutput
from singer_core.render.camera import CameraParams
from singer_core.render.params import GSPLAT_ALPHA_MAX, GSPLAT_ALPHA_MIN, GSPLAT_TRANSMITTANCE_MIN, RenderParams
from singer_core.render.sh_eval import sh_to_rgb
from singer_core.render.torch_backend import check_render_inputs
from singer_core.scene.gaussian_scene import GaussianScene


def _import_gsplat():
    try:
        import gsplat
    except ImportError as e:
        raise RenderError(
            f"render.backend=gsplat needs the gsplat package ({e}); pip install gsplat or use render.backend=torch"
        ) from e
    return gsplat


def rigid_inverse(world_from_camera: torch.Tensor) -> torch.Tensor:
    """[B, 4, 4] rigid transforms -> their inverses (camera-from-world `viewmats`), exactly R^T, -R^T t."""
    rot_t = world_from_camera[:, :3, :3].transpose(1, 2)
    out = torch.zeros_like(world_from_camera)
    out[:, :3, :3] = rot_t
    out[:, :3, 3] = -(rot_t @ world_from_camera[:, :3, 3:])[..., 0]
    out[:, 3, 3] = 1.0
    return out


class GsplatRenderer:
    """gsplat.rasterization behind the `Renderer` protocol (CUDA only)."""

    def __init__(
        self, scene: GaussianScene, camera: CameraParams, params: RenderParams, device: str | torch.device = "cuda"
    ) -> None:
        try:
            dev = torch.device(device)
        except (RuntimeError, TypeError) as e:
            raise RenderError(f"device '{device}' is not a torch device ({e}); use device=cuda") from e
        if dev.type != "cuda" or not torch.cuda.is_available():
            raise RenderError(
                f"render.backend=gsplat needs a CUDA device (got device={device}, CUDA available: "
                f"{torch.cuda.is_available()}); use render.backend=torch"
            )
        fixed = {"alpha_min": GSPLAT_ALPHA_MIN, "alpha_max": GSPLAT_ALPHA_MAX}
        fixed["transmittance_min"] = GSPLAT_TRANSMITTANCE_MIN
        for key, value in fixed.items():
            if not np.isclose(getattr(params, key), value, rtol=1e-6, atol=0.0):
                raise RenderError(
                    f"render.{key}={getattr(params, key)} cannot be honoured by gsplat, which hard-codes {value}; "
                    f"set render.{key}={value} or use render.backend=torch"
                )
        self._gsplat = _import_gsplat()
        self.camera, self.params, self.device = camera, params, dev
        self.num_gaussians = scene.num_gaussians
        self.sh_degree = scene.sh_degree
        f32 = torch.float32
        self.means = torch.as_tensor(scene.means, dtype=f32, device=dev).contiguous()
        self.quats_wxyz = torch.as_tensor(scene.quats[:, [3, 0, 1, 2]], dtype=f32, device=dev).contiguous()
        self.scales = torch.as_tensor(np.exp(scene.log_scales), dtype=f32, device=dev).contiguous()
        self.opacities = torch.as_tensor(scene.opacities, dtype=f32, device=dev).contiguous()
        self.sh = torch.as_tensor(scene.sh, dtype=f32, device=dev).contiguous()  # [N, K, 3]
        self.K = torch.as_tensor(camera.K(), dtype=f32, device=dev)
        self.background = torch.as_tensor(params.background, dtype=f32, device=dev)
        self.near = max(float(camera.near), float(params.near_plane))

    def render(self, world_from_camera: torch.Tensor, channels: torch.Tensor | None = None,
               channels_only: bool = False) -> RenderOutput:
        """world_from_camera: [B, 4, 4]; channels: [N, C] or None. Same outputs as TorchSplatRenderer.render;
        channels_only is accepted and ignored (gsplat rasterises colour and channels in one pass anyway)."""
        check_render_inputs(world_from_camera, channels, self.num_gaussians)
        poses = world_from_camera.to(self.device, torch.float32)
        ch = None if channels is None else channels.to(self.device, torch.float32).contiguous()
        step = self.params.max_batch
        parts = [self._render_chunk(poses[i : i + step], ch) for i in range(0, len(poses), step)]
        return RenderOutput(
            rgb=torch.cat([p[0] for p in parts]),
            depth=torch.cat([p[1] for p in parts]),
            alpha=torch.cat([p[2] for p in parts]),
            channels=None if ch is None else torch.cat([p[3] for p in parts]),
        )

    def _render_chunk(self, poses: torch.Tensor, ch: torch.Tensor | None):
        b = poses.shape[0]
        viewmats = rigid_inverse(poses).contiguous()
        if ch is None:  # gsplat evaluates the SH itself
            colors, sh_degree, bg = self.sh, self.sh_degree, self.background
        else:  # N-D colours: rgb (evaluated here, per camera when view-dependent) + the channels
            sh_degree = None
            if self.sh_degree == 0:
                rgb = sh_to_rgb(0, self.sh, self.means)  # direction unused at degree 0
                colors = torch.cat([rgb, ch], dim=1)  # [N, 3 + C]
            else:
                dirs = self.means[None] - poses[:, None, :3, 3]  # [B, N, 3]
                rgb = sh_to_rgb(self.sh_degree, self.sh, dirs)  # [B, N, 3]
                colors = torch.cat([rgb, ch.expand(b, -1, -1)], dim=2)
            bg = torch.cat([self.background, self.background.new_zeros(ch.shape[1])])
        out, alphas, _ = self._gsplat.rasterization(
            self.means,
            self.quats_wxyz,
            self.scales,
            self.opacities,
            colors.contiguous(),
            viewmats,
            self.K.expand(b, 3, 3).contiguous(),
            self.camera.width,
            self.camera.height,
            near_plane=self.near,
            far_plane=float(self.camera.far),
            radius_clip=0.0,
            eps2d=self.params.eps2d,
            sh_degree=sh_degree,
            packed=True,
            tile_size=self.params.tile_size,
            backgrounds=bg.expand(b, -1).contiguous(),
            render_mode="RGB+ED",
            rasterize_mode="classic",
        )
        rgb = out[..., :3].clamp(0.0, 1.0)  # RenderOutput's range (high SH bands can overshoot 1)
        return rgb, out[..., -1].contiguous(), alphas[..., 0].contiguous(), out[..., 3:-1].contiguous()
