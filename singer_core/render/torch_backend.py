"""`TorchSplatRenderer`: the project's own EWA splatting in vectorised torch (CPU or CUDA).

It follows gsplat 1.5's "classic" pipeline step by step so the two backends agree pixel for pixel
up to float rounding (tests/render/test_gsplat_backend.py checks PSNR >= 40 dB):

1. project: camera-z and screen-space culling, 3D covariance R S S^T R^T (xyzw quats, precomputed per
   scene), Jacobian of the pinhole with gsplat's clamp of the tangent to 1.3x the field of view, 2D
   covariance + eps2d, conic, per-axis radius ceil(extend * sqrt(cov_ii)) with
   extend = min(radius_sigma, sqrt(2 ln(opacity / alpha_min))) (beyond it alpha < alpha_min anyway);
2. bin: gaussian-tile pairs ordered by (camera, tile, depth): depth sort first, then a stable sort by
   tile key;
3. composite: every pair evaluates its tile's pixels, alpha = min(alpha_max, o exp(-1/2 d^T S^-1 d)),
   alpha < alpha_min is skipped, and a pixel stops before its transmittance would fall to
   transmittance_min (the Gaussian that would cross it is excluded, as in gsplat). Transmittance is
   a cumulative product of (1 - alpha) along each tile's depth-sorted pairs; tiles of similar load are
   padded into dense [tiles, pixels, pairs] blocks so that scan is one cumprod and the colour sum a bmm.
   On CPU the default (`render.cpu_compositor=numba`) is instead a numba loop with the same arithmetic
   that stops each pixel once it is opaque (cpu_composite.py); this dense version stays for CUDA and as
   its reference.

On CPU with the numba compositor, steps 1 and 2 are numba too: one loop per camera projects and culls each
Gaussian in registers (cpu_project.py; the torch `_project` is its reference) and a counting sort bins the pairs.

Pixel centres are at (i + 0.5, j + 0.5). Outputs follow `RenderOutput`.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from singer_core.errors import RenderError
from singer_core.render.base import RenderOutput
from singer_core.render.camera import CameraParams
from singer_core.render.params import RenderParams
from singer_core.render.sh_eval import SH_C0, sh_to_rgb
from singer_core.scene.gaussian_scene import GaussianScene


def resolve_device(device: str | torch.device) -> torch.device:
    """torch.device from a config string, with a clear error when CUDA is asked for but absent."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as e:
        raise RenderError(f"device '{device}' is not a torch device ({e}); use 'cpu' or 'cuda'") from e
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise RenderError(f"device '{device}' needs CUDA, which this machine lacks; use device=cpu")
    return dev


def covariance_from_quat_scale(quats_xyzw: torch.Tensor, scales: torch.Tensor) -> torch.Tensor:
    """World covariances R diag(s^2) R^T. quats_xyzw: [N, 4] (normalised here), scales: [N, 3] m -> [N, 3, 3]."""
    q = quats_xyzw / quats_xyzw.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    x, y, z, w = q.unbind(-1)
    rot = torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(-1, 3, 3)  # fmt: skip
    m = rot * scales[:, None, :]
    return m @ m.transpose(1, 2)


def check_render_inputs(world_from_camera: torch.Tensor, channels: torch.Tensor | None, n_gaussians: int) -> None:
    """Shape checks shared by both backends."""
    if world_from_camera.ndim != 3 or tuple(world_from_camera.shape[1:]) != (4, 4):
        raise RenderError(f"world_from_camera must be [B, 4, 4], got {tuple(world_from_camera.shape)}")
    if channels is not None and (channels.ndim != 2 or channels.shape[0] != n_gaussians):
        raise RenderError(f"channels must be [N={n_gaussians}, C], got {tuple(channels.shape)}")


class TorchSplatRenderer:
    """EWA splatting of a fixed scene from batches of poses; see the module docstring."""

    def __init__(
        self, scene: GaussianScene, camera: CameraParams, params: RenderParams, device: str | torch.device = "cpu"
    ) -> None:
        self.scene_name = scene.name
        self.camera = camera
        self.params = params
        self.device = resolve_device(device)
        self.num_gaussians = scene.num_gaussians
        self.sh_degree = scene.sh_degree
        self.near = max(float(camera.near), float(params.near_plane))
        self.far = float(camera.far)
        dev, f32 = self.device, torch.float32

        # Per-scene precomputation: Gaussians that can never reach alpha_min are dropped for good.
        keep = np.flatnonzero(scene.opacities >= params.alpha_min)
        self._keep = torch.as_tensor(keep, device=dev)
        self.means = torch.as_tensor(scene.means[keep], dtype=f32, device=dev)
        quats = torch.as_tensor(scene.quats[keep], dtype=torch.float64)
        scales = torch.as_tensor(np.exp(scene.log_scales[keep]), dtype=torch.float64)
        self.covs = covariance_from_quat_scale(quats, scales).to(dev, f32)  # [N, 3, 3] world m^2
        self.opacities = torch.as_tensor(scene.opacities[keep], dtype=f32, device=dev)
        ratio = (self.opacities / params.alpha_min).clamp_min(1.0)
        self.extend = torch.sqrt(2.0 * torch.log(ratio)).clamp_max(params.radius_sigma)  # [N] sigmas
        self.sh = torch.as_tensor(scene.sh[keep], dtype=f32, device=dev)  # [N, K, 3]
        self._rgb0 = (SH_C0 * self.sh[:, 0] + 0.5).clamp_min(0.0) if self.sh_degree == 0 else None
        self.background = torch.as_tensor(params.background, dtype=f32, device=dev)
        self._evals_per_chunk = EVALS_PER_CHUNK.get(dev.type, EVALS_PER_CHUNK["cuda"])
        self._composite_fn = self._composite
        self._project_fn = self._project
        self._numba_bin = None
        if dev.type == "cpu" and params.cpu_compositor == "numba":
            from singer_core.render import cpu_composite, cpu_project  # imports numba: only where it is used

            self._numba_composite = cpu_composite.composite
            self._numba_bin = cpu_composite.bin_pairs
            self._numba_project = cpu_project.project
            self._composite_fn = self._composite_numba
            self._project_fn = self._project_numba

        # Image and tile geometry.
        self.width, self.height = camera.width, camera.height
        self.fx, self.fy, self.cx, self.cy = camera.fx, camera.fy, camera.cx, camera.cy
        ts = params.tile_size
        self.tile_size = ts
        self.tiles_x, self.tiles_y = math.ceil(self.width / ts), math.ceil(self.height / ts)
        self._lpix = torch.arange(ts, dtype=f32, device=dev) + 0.5  # pixel centres inside a tile
        tan_x, tan_y = 0.5 * self.width / self.fx, 0.5 * self.height / self.fy
        self._lim_x = ((self.width - self.cx) / self.fx + 0.3 * tan_x, self.cx / self.fx + 0.3 * tan_x)
        self._lim_y = ((self.height - self.cy) / self.fy + 0.3 * tan_y, self.cy / self.fy + 0.3 * tan_y)
        # Bounds for the early screen-space cull (see _project).
        self.means_t = self.means.T.contiguous()  # [3, N]
        self._ext_sigma = self.extend * torch.as_tensor(np.exp(scene.log_scales[keep]).max(1), dtype=f32, device=dev)
        self._kx = self.fx * math.sqrt(1.0 + max(self._lim_x) ** 2)
        self._ky = self.fy * math.sqrt(1.0 + max(self._lim_y) ** 2)
        self._sqrt_eps = math.sqrt(params.eps2d)
        if self._numba_bin is not None:  # the numba projection's inputs, float32 as torch rounds them
            self._covs6 = self.covs[:, [0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]].contiguous()
            self._intr = np.array([self.fx, self.fy, self.cx, self.cy, self.near, self.far, self._kx, self._ky,
                                   self._sqrt_eps, params.eps2d, *self._lim_x, *self._lim_y], np.float32)
            self._size = np.array([self.width, self.height], np.float32)

    # --- public API ------------------------------------------------------------------------
    def render(self, world_from_camera: torch.Tensor, channels: torch.Tensor | None = None,
               channels_only: bool = False) -> RenderOutput:
        """world_from_camera: [B, 4, 4] (x_W = T x_C, OpenCV camera); channels: [N, C] or None.

        Returns RenderOutput with rgb [B, H, W, 3], depth [B, H, W] (camera z, m), alpha [B, H, W],
        channels [B, H, W, C] (no background) on this renderer's device. channels_only: composite the channels
        alone (rgb, depth and alpha come back None): what the semantic field reads, the same channel values bit
        for bit (each feature is its own sum) for a sixth of the compositing's feature work.
        """
        check_render_inputs(world_from_camera, channels, self.num_gaussians)
        poses = world_from_camera.to(self.device, torch.float32)
        ch = None
        if channels is not None:
            ch = channels.to(self.device, torch.float32)[self._keep]
        only = channels_only and ch is not None
        step = self.params.max_batch
        parts = [self._render_chunk(poses[i : i + step], ch, only) for i in range(0, len(poses), step)]
        feats = torch.cat(parts) if len(parts) != 1 else parts[0]  # [B, H, W, 5 + C] (only: [B, H, W, C])
        if only:
            return RenderOutput(rgb=None, depth=None, alpha=None, channels=feats.contiguous())
        alpha = feats[..., 4].contiguous()
        rgb = (feats[..., :3] + (1.0 - alpha)[..., None] * self.background).clamp_(0.0, 1.0)  # RenderOutput's range
        depth = feats[..., 3] / alpha.clamp_min(1e-10)
        channels_out = feats[..., 5:].contiguous() if ch is not None else None
        return RenderOutput(rgb=rgb, depth=depth, alpha=alpha, channels=channels_out)

    # --- pipeline ----------------------------------------------------------------------------
    def _render_chunk(self, poses: torch.Tensor, ch: torch.Tensor | None, only: bool = False) -> torch.Tensor:
        """poses: [B, 4, 4] -> accumulated features [B, H, W, 5 + C] = (rgb, depth*w, alpha, channels), or with
        `only` the channels alone [B, H, W, C]."""
        b = poses.shape[0]
        n_feat = ch.shape[1] if only else 5 + (0 if ch is None else ch.shape[1])
        ts, tx_n, ty_n = self.tile_size, self.tiles_x, self.tiles_y
        out = torch.zeros(b * ty_n * tx_n, ts * ts, n_feat, device=self.device)
        proj = self._project_fn(poses)
        if proj is not None:
            bidx, gidx, u, v, z, conic, rx, ry = proj
            feats = ch[gidx] if only else self._features(poses, bidx, gidx, z, ch)
            geom = torch.cat([u[:, None], v[:, None], conic, torch.log(self.opacities[gidx])[:, None]], dim=1)
            row, key = self._bin(bidx, u, v, rx, ry)
            if row.numel():
                self._composite_fn(out, row, key, geom, feats)
        out = out.view(b, ty_n, tx_n, ts, ts, n_feat).permute(0, 1, 3, 2, 4, 5)
        return out.reshape(b, ty_n * ts, tx_n * ts, n_feat)[:, : self.height, : self.width]

    def _project(self, poses: torch.Tensor):
        """EWA projection of all (camera, Gaussian) pairs; returns the visible ones (1D, sorted by depth).

        A conservative screen-space test runs first on every pair: with |J row| <= f sqrt(1 + lim^2) / z
        and cov <= max_scale^2 I, each footprint radius is bounded before any covariance is projected,
        so only pairs that can touch the image pay for the full EWA step (which then culls exactly).
        """
        b = poses.shape[0]
        rot_cw = poses[:, :3, :3].transpose(1, 2)  # rows: camera axes in world
        t_cw = -(rot_cw @ poses[:, :3, 3:])  # [B, 3, 1]
        xyz = torch.matmul(rot_cw, self.means_t) + t_cw  # [B, 3, N] camera coordinates
        x, y, z = xyz.unbind(1)
        rz = 1.0 / z
        u = x * rz * self.fx + self.cx
        v = y * rz * self.fy + self.cy
        rxb = (self._kx * rz + self._sqrt_eps) * self._ext_sigma + 1.0  # >= the exact radius below
        ryb = (self._ky * rz + self._sqrt_eps) * self._ext_sigma + 1.0
        ok = (z > self.near) & (z < self.far) & (u + rxb > 0) & (u - rxb < self.width)
        ok &= (v + ryb > 0) & (v - ryb < self.height)
        bidx, gidx = torch.nonzero(ok, as_tuple=True)
        if bidx.numel() == 0:
            return None
        x, y, z, rz, u, v = (t[bidx, gidx] for t in (x, y, z, rz, u, v))
        # Jacobian rows times R_cw, with gsplat's clamp of the tangent to 1.3x the field of view.
        tx = z * (x * rz).clamp(-self._lim_x[1], self._lim_x[0])
        ty = z * (y * rz).clamp(-self._lim_y[1], self._lim_y[0])
        rows = rot_cw.reshape(b, 9)
        rows = rows[bidx] if b > 1 else rows.expand(len(bidx), 9)
        t0 = (self.fx * rz)[:, None] * rows[:, 0:3] - (self.fx * tx * rz * rz)[:, None] * rows[:, 6:9]
        t1 = (self.fy * rz)[:, None] * rows[:, 3:6] - (self.fy * ty * rz * rz)[:, None] * rows[:, 6:9]
        cov = self.covs[gidx]  # [M, 3, 3]
        s0 = (cov @ t0[:, :, None])[..., 0]
        a = (t0 * s0).sum(-1) + self.params.eps2d
        bb = (t1 * s0).sum(-1)
        c = (t1 * (cov @ t1[:, :, None])[..., 0]).sum(-1) + self.params.eps2d
        det = a * c - bb * bb
        ext = self.extend[gidx]
        rx = torch.ceil(ext * a.clamp_min(0).sqrt())
        ry = torch.ceil(ext * c.clamp_min(0).sqrt())
        ok = (det > 0) & (u + rx > 0) & (u - rx < self.width) & (v + ry > 0) & (v - ry < self.height)
        keep = torch.nonzero(ok, as_tuple=True)[0]
        if keep.numel() == 0:
            return None
        # Front to back; the tile sort below is stable. Stable here too, so Gaussians at exactly equal depth
        # (procedural surfels seen square-on) keep (camera, index) order whatever else is in the batch.
        keep = keep[torch.argsort(z[keep], stable=True)]
        inv = 1.0 / det[keep]
        conic = torch.stack([c[keep] * inv, -bb[keep] * inv, a[keep] * inv], dim=-1)  # [M, 3]
        return bidx[keep], gidx[keep], u[keep], v[keep], z[keep], conic, rx[keep], ry[keep]

    def _project_numba(self, poses: torch.Tensor):
        """`_project`'s visible pairs from one numba loop per camera (cpu_project.py), each camera's depth-sorted."""
        return self._numba_project(poses, self.means, self._covs6, self.extend, self._ext_sigma, self._intr, self._size)

    def _features(self, poses, bidx, gidx, z, ch) -> torch.Tensor:
        """Per visible pair: [M, 5 + C] = (rgb from SH seen from this camera, camera z, 1, channels)."""
        if self._rgb0 is not None:
            rgb = self._rgb0[gidx]
        else:
            dirs = self.means[gidx] - poses[bidx, :3, 3]
            rgb = sh_to_rgb(self.sh_degree, self.sh[gidx], dirs)
        cols = [rgb, z[:, None], torch.ones_like(z)[:, None]]
        if ch is not None:
            cols.append(ch[gidx])
        return torch.cat(cols, dim=1)

    def _bin(self, bidx, u, v, rx, ry):
        """Gaussian-tile pairs sorted by (camera, tile, depth): (row of the visible Gaussian [P], tile key [P]).

        The visible Gaussians arrive depth-sorted, so one stable sort by tile key gives the order. Keys
        use the narrowest integer type that holds them: torch's radix sort costs per key byte.
        """
        ts, tx_n, ty_n = self.tile_size, self.tiles_x, self.tiles_y
        n_keys = (int(bidx.max()) + 1) * tx_n * ty_n if bidx.numel() else 1
        itype = torch.int16 if n_keys < 2**15 else torch.int32
        x0 = torch.floor((u - rx) / ts).clamp(0, tx_n).to(torch.int32)
        x1 = torch.ceil((u + rx) / ts).clamp(0, tx_n).to(torch.int32)
        y0 = torch.floor((v - ry) / ts).clamp(0, ty_n).to(torch.int32)
        y1 = torch.ceil((v + ry) / ts).clamp(0, ty_n).to(torch.int32)
        if self._numba_bin is not None:  # CPU: a counting sort, the same order without sorting
            return self._numba_bin(bidx, (x0, x1, y0, y1), tx_n, ty_n)
        w = x1 - x0
        count = (w * (y1 - y0)).long()
        row = torch.repeat_interleave(torch.arange(len(u), device=u.device), count)
        # pair k of a Gaussian covers tile (x0 + k % w, y0 + k // w); key = base + k + (k // w) (tx_n - w)
        base = (bidx.to(torch.int32) * ty_n + y0) * tx_n + x0
        first = (torch.cumsum(count, 0) - count).to(torch.int32)
        tab = torch.stack([first, w, base])[:, row]  # [3, P] per pair: first pair index, width, base key
        k = torch.arange(len(row), device=u.device, dtype=torch.int32) - tab[0]
        wf = tab[1].float()
        k_div_w = (k.float() + 0.5).div_(wf).floor_()  # exact for these small integers
        key = (tab[2] + k + k_div_w.mul_(tx_n - wf).to(torch.int32)).to(itype)
        key, order = torch.sort(key, stable=True)
        return row[order], key

    def _composite_numba(
        self, out: torch.Tensor, row: torch.Tensor, key: torch.Tensor, geom: torch.Tensor, feats: torch.Tensor
    ) -> None:
        """`_composite`'s result from the numba CPU kernels, each pixel stopping once opaque (cpu_composite.py)."""
        p = self.params
        tiles = (self.tiles_x, self.tiles_y, self.tile_size)
        self._numba_composite(out, row, key, geom, feats, tiles, (p.alpha_min, p.alpha_max, p.transmittance_min))

    def _composite(self, out, row, key, geom, feats) -> None:
        """Front-to-back compositing of the sorted pairs into out [tiles, ts*ts, F] (in place).

        row, key: [P] visible-Gaussian row and tile key of each pair; geom: [M, 6] per visible Gaussian
        (u, v, conic a, b, c, log opacity); feats: [M, F]. Tiles are sorted by load and processed in
        chunks of about `EVALS_PER_CHUNK` pixel evaluations, each chunk padded to a dense
        [tiles, pixels, pairs] block, so the scan over pairs is a plain cumprod and the colour sum a bmm.
        """
        ts, pix, p = self.tile_size, self.tile_size**2, self.params
        tiles, counts = torch.unique_consecutive(key, return_counts=True)
        starts = torch.cumsum(counts, 0) - counts
        by_load = torch.argsort(counts, stable=True)
        counts_sorted = counts[by_load]
        # One column-major table per visible Gaussian (rows: u, v, conic a, b, c, log opacity, features);
        # the extra last column pads: log opacity -inf gives alpha 0 everywhere.
        table = torch.cat([geom, feats], dim=1)
        table = torch.cat([table, table.new_zeros(1, table.shape[1])]).T.contiguous()  # [6 + F, M + 1]
        table[5, -1] = -math.inf
        row = torch.cat([row, row.new_full((1,), table.shape[1] - 1)])
        bounds = chunk_bounds(counts_sorted, max(1, self._evals_per_chunk // pix))
        for i, j in zip(bounds[:-1], bounds[1:]):
            sel = by_load[i:j]
            n_slots = int(counts_sorted[j - 1])
            slot = torch.arange(n_slots, device=key.device)
            idx = torch.where(slot < counts[sel, None], starts[sel, None] + slot, row.shape[0] - 1)  # [nt, L]
            g = table[:, row[idx]]  # [6 + F, nt, L]
            tile = tiles[sel]
            ox = (tile % self.tiles_x * ts).to(g.dtype)
            oy = (torch.div(tile, self.tiles_x, rounding_mode="floor") % self.tiles_y * ts).to(g.dtype)
            dx = (g[0] - ox[:, None])[None] - self._lpix[:, None, None]  # [ts, nt, L] gaussian minus pixel
            dy = (g[1] - oy[:, None])[None] - self._lpix[:, None, None]
            # log alpha = log o - (a dx^2 / 2 + b dx dy + c dy^2 / 2) = qy + dx * h, for [ts(y), ts(x), nt, L]
            h = (dx * g[2]).mul_(-0.5)[None] - (dy * g[3])[:, None]
            qy = (dy * dy).mul_(-0.5 * g[4]).add_(g[5])
            alpha = torch.addcmul(qy[:, None], dx[None], h).view(pix, len(sel), n_slots)
            alpha = alpha.exp_().clamp_max_(p.alpha_max)
            torch.nn.functional.threshold_(alpha, p.alpha_min, 0.0)  # skip alpha < alpha_min
            t_after = torch.cumprod(1.0 - alpha, dim=-1)  # transmittance after each pair
            t_before = torch.nn.functional.pad(t_after[..., :-1], (1, 0), value=1.0)
            weight = t_before.mul_(alpha).mul_(t_after > p.transmittance_min)  # gsplat stops before T_min
            res = torch.bmm(weight.transpose(0, 1), g[6:].permute(1, 2, 0))  # [nt, pix, F]
            out.index_copy_(0, tile.long(), res)


def chunk_bounds(counts_sorted: torch.Tensor, slots: int) -> list[int]:
    """Cut tiles with ascending pair counts [T] into runs [b_k, b_k+1) whose padded size
    (run length x its largest count) stays within `slots` (a single larger tile gets a run of its own)."""
    c = counts_sorted.tolist()
    bounds, i, n = [0], 0, len(c)
    while i < n:
        lo, hi = i + 1, n  # largest j with (j - i) * c[j - 1] <= slots, at least i + 1
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if (mid - i) * c[mid - 1] <= slots:
                lo = mid
            else:
                hi = mid - 1
        bounds.append(lo)
        i = lo
    return bounds


# Pixel evaluations per compositing chunk: small on CPU so temporaries stay in cache, large on CUDA
# so kernel launches stay few.
EVALS_PER_CHUNK = {"cpu": 1 << 16, "cuda": 1 << 24}
