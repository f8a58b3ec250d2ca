"""Numba CPU projection for `TorchSplatRenderer` (the CPU default with `render.cpu_compositor=numba`).

Why: the torch projection (`TorchSplatRenderer._project`, the reference) runs each step over every
(camera, Gaussian) pair as its own tensor pass, then gathers the survivors with 2D advanced indexing and projects
their covariances as [M, 3, 3] bmms: ~5 ms of a 14 ms office frame at 128x72 on one core, most of it in
`aten::index`. Here one loop per camera does the early cull, the EWA step and the exact cull for each Gaussian
in registers and writes only the visible ones (~15 % of the pairs indoors).

The arithmetic is the torch projection's, op for op in float32 (camera coordinates as a 3-term dot product of
R^T's rows, the Jacobian with gsplat's tangent clamp, the 2D covariance J Sigma J^T + eps2d, per-axis radii,
the conic). On the project's CPU box the two agree bit for bit (pairs, values, renders). Another BLAS could round
the torch path's two matrix products differently (~1 ulp, and a pair on a culling edge may flip), so
tests/render/test_numba_projection.py allows that much.

Order: the visible pairs of each camera are sorted by depth (stable, so equal depths keep Gaussian order), cameras
one after the other. The torch path sorts all cameras' pairs together; binning groups pairs by (camera, tile)
with a stable sort, so both give each tile the same pairs in the same order.
"""

from __future__ import annotations

import numpy as np
import torch

from singer_core.render.cpu_composite import _jit


@_jit(nogil=True)
def _project_all(
    poses: np.ndarray, means: np.ndarray, covs: np.ndarray, extend: np.ndarray, ext_sigma: np.ndarray,
    intr: np.ndarray, size: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """poses [B, 4, 4] world-from-camera; means [N, 3]; covs [N, 6] (xx, xy, xz, yy, yz, zz); extend, ext_sigma [N];
    intr: float32 [fx, fy, cx, cy, near, far, kx, ky, sqrt_eps, eps2d, lim_x0, lim_x1, lim_y0, lim_y1];
    size: float32 [width, height].

    Returns (idx [M, 2] int64: camera, Gaussian; vals [M, 8] float32: u, v, z, conic a, b, c, rx, ry), cameras in
    order, each camera's pairs depth-sorted.
    """
    n_cam, n = poses.shape[0], means.shape[0]
    fx, fy, cx, cy, near, far = intr[0], intr[1], intr[2], intr[3], intr[4], intr[5]
    kx, ky, sqrt_eps, eps2d = intr[6], intr[7], intr[8], intr[9]
    lim_x0, lim_x1, lim_y0, lim_y1 = intr[10], intr[11], intr[12], intr[13]
    width, height = size[0], size[1]
    zero, one = np.float32(0.0), np.float32(1.0)
    idx_all = np.empty((n_cam * n, 2), np.int64)
    vals_all = np.empty((n_cam * n, 8), np.float32)
    g_buf = np.empty(n, np.int64)
    v_buf = np.empty((n, 8), np.float32)
    z_buf = np.empty(n, np.float32)
    out = 0
    for b in range(n_cam):
        # rot_cw = R^T (rows: camera axes in world), t_cw = -(R^T t)
        r00, r01, r02 = poses[b, 0, 0], poses[b, 1, 0], poses[b, 2, 0]
        r10, r11, r12 = poses[b, 0, 1], poses[b, 1, 1], poses[b, 2, 1]
        r20, r21, r22 = poses[b, 0, 2], poses[b, 1, 2], poses[b, 2, 2]
        px, py, pz = poses[b, 0, 3], poses[b, 1, 3], poses[b, 2, 3]
        tx_ = -(r00 * px + r01 * py + r02 * pz)
        ty_ = -(r10 * px + r11 * py + r12 * pz)
        tz_ = -(r20 * px + r21 * py + r22 * pz)
        m = 0
        for g in range(n):
            mx, my, mz = means[g, 0], means[g, 1], means[g, 2]
            z = (r20 * mx + r21 * my + r22 * mz) + tz_
            if not (z > near and z < far):
                continue
            x = (r00 * mx + r01 * my + r02 * mz) + tx_
            y = (r10 * mx + r11 * my + r12 * mz) + ty_
            rz = one / z
            u = x * rz * fx + cx
            v = y * rz * fy + cy
            es = ext_sigma[g]
            rxb = (kx * rz + sqrt_eps) * es + one
            ryb = (ky * rz + sqrt_eps) * es + one
            if not (u + rxb > zero and u - rxb < width and v + ryb > zero and v - ryb < height):
                continue
            # Jacobian rows times R_cw, with gsplat's clamp of the tangent to 1.3x the field of view
            xr = min(max(x * rz, -lim_x1), lim_x0)
            yr = min(max(y * rz, -lim_y1), lim_y0)
            tx = z * xr
            ty = z * yr
            fxr, fyr = fx * rz, fy * rz
            kxr = fx * tx * rz * rz
            kyr = fy * ty * rz * rz
            a0, a1, a2 = fxr * r00 - kxr * r20, fxr * r01 - kxr * r21, fxr * r02 - kxr * r22
            b0, b1, b2 = fyr * r10 - kyr * r20, fyr * r11 - kyr * r21, fyr * r12 - kyr * r22
            cxx, cxy, cxz, cyy, cyz, czz = covs[g, 0], covs[g, 1], covs[g, 2], covs[g, 3], covs[g, 4], covs[g, 5]
            s0 = cxx * a0 + cxy * a1 + cxz * a2
            s1 = cxy * a0 + cyy * a1 + cyz * a2
            s2 = cxz * a0 + cyz * a1 + czz * a2
            a = (a0 * s0 + a1 * s1 + a2 * s2) + eps2d
            bb = b0 * s0 + b1 * s1 + b2 * s2
            q0 = cxx * b0 + cxy * b1 + cxz * b2
            q1 = cxy * b0 + cyy * b1 + cyz * b2
            q2 = cxz * b0 + cyz * b1 + czz * b2
            c = (b0 * q0 + b1 * q1 + b2 * q2) + eps2d
            det = a * c - bb * bb
            ext = extend[g]
            rx = np.float32(np.ceil(ext * np.sqrt(max(a, zero))))
            ry = np.float32(np.ceil(ext * np.sqrt(max(c, zero))))
            if not (det > zero and u + rx > zero and u - rx < width and v + ry > zero and v - ry < height):
                continue
            inv = one / det
            g_buf[m] = g
            z_buf[m] = z
            v_buf[m, 0], v_buf[m, 1], v_buf[m, 2] = u, v, z
            v_buf[m, 3], v_buf[m, 4], v_buf[m, 5] = c * inv, -bb * inv, a * inv
            v_buf[m, 6], v_buf[m, 7] = rx, ry
            m += 1
        order = np.argsort(z_buf[:m], kind="mergesort")  # stable: equal depths keep Gaussian order
        for k in range(m):
            j = order[k]
            idx_all[out, 0] = b
            idx_all[out, 1] = g_buf[j]
            for f in range(8):
                vals_all[out, f] = v_buf[j, f]
            out += 1
    return idx_all[:out], vals_all[:out]


def project(
    poses: torch.Tensor, means: torch.Tensor, covs6: torch.Tensor, extend: torch.Tensor, ext_sigma: torch.Tensor,
    intr: np.ndarray, size: np.ndarray,
):
    """`TorchSplatRenderer._project`'s visible pairs from the numba kernel (CPU float32 tensors in and out):
    (bidx, gidx, u, v, z, conic [M, 3], rx, ry), or None when nothing is visible."""
    idx, vals = _project_all(poses.detach().contiguous().numpy(), means.numpy(), covs6.numpy(), extend.numpy(),
                                ext_sigma.numpy(), intr, size)
    if idx.shape[0] == 0:
        return None
    idx_t, vals_t = torch.from_numpy(idx), torch.from_numpy(vals)
    return (idx_t[:, 0], idx_t[:, 1], vals_t[:, 0], vals_t[:, 1], vals_t[:, 2], vals_t[:, 3:6], vals_t[:, 6],
            vals_t[:, 7])
