"""The numba CPU projection (cpu_project.py) against the torch projection it replaces on CPU (its reference).

Both compute each pair's terms in float32 with the same operations; what differs is how BLAS rounds the torch
path's two matrix products. On the AMD EPYC box the two agree bit for bit (pairs, values and renders). On an Intel
Xeon with AVX-512 (2026-12-18) pixel coordinates up to ~200 px differ by up to 3.5e-4 px (~1.5e-6 relative), depths by
1e-7 relative, conic terms by 5e-6 of the pair's largest; near-equal depths can swap, and 100 of 73,728 rendered
pixels (0.14 %) move by up to 0.06 where a pair sits on a threshold. The tests allow those: 1e-3 px on u and v, 1e-5 relative on
z, 2e-5 of a pair's largest conic term on its conic, radii equal but for 0.01 % of the pairs, culling-edge flips of
at most 0.01 % of the pairs, depth order up to rounding, and renders equal to 1e-5 but in at most 0.5 % of the pixels
(and by at most 0.1 there).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from singer_core.render import RenderParams, TorchSplatRenderer
from tests.render.test_numba_compositor import assert_outputs_close, random_poses
from tests.render.test_torch_backend import CAM, random_scene


def by_pair(proj) -> dict[tuple[int, int], np.ndarray]:
    """(camera, Gaussian) -> [u, v, z, conic a, b, c, rx, ry] of a projection's visible pairs."""
    bidx, gidx, u, v, z, conic, rx, ry = proj
    vals = torch.stack([u, v, z, *conic.T, rx, ry], dim=1).numpy()
    return {(int(b), int(g)): vals[i] for i, (b, g) in enumerate(zip(bidx.tolist(), gidx.tolist()))}


def test_same_pairs_and_values_as_the_torch_projection(office):
    scene, cam, poses = office
    r = TorchSplatRenderer(scene, cam, RenderParams())
    assert r._project_fn == r._project_numba
    for i in range(0, 16, 4):
        fast, ref = by_pair(r._project_numba(poses[i : i + 4])), by_pair(r._project(poses[i : i + 4]))
        assert len(ref) > 20_000
        assert len(fast.keys() ^ ref.keys()) <= 1e-4 * len(ref)
        common = sorted(fast.keys() & ref.keys())
        f, e = np.stack([fast[k] for k in common]), np.stack([ref[k] for k in common])
        np.testing.assert_allclose(f[:, :2], e[:, :2], rtol=0, atol=1e-3, err_msg="u, v (px)")
        np.testing.assert_allclose(f[:, 2], e[:, 2], rtol=1e-5, atol=1e-6, err_msg="z (m)")
        scale = np.abs(e[:, 3:6]).max(axis=1, keepdims=True)  # a conic term against the pair's largest
        assert (np.abs(f[:, 3:6] - e[:, 3:6]) <= 2e-5 * scale).all(), "conic"
        assert (f[:, 6:] != e[:, 6:]).any(axis=1).mean() <= 1e-4, "radii"


def test_each_camera_is_depth_sorted_in_the_torch_order(office):
    """Per camera, the numba pairs come in the order the torch path's global stable depth sort gives that camera:
    binning is a stable sort by (camera, tile), so every tile then sees the same pairs in the same order."""
    scene, cam, poses = office
    r = TorchSplatRenderer(scene, cam, RenderParams())
    fast, ref = r._project_numba(poses[:4]), r._project(poses[:4])
    assert bool((fast[0][1:] >= fast[0][:-1]).all())  # cameras one after the other
    for b in range(4):
        f_g, r_g = fast[1][fast[0] == b], ref[1][ref[0] == b]
        z = fast[4][fast[0] == b]
        assert bool((z[1:] >= z[:-1]).all())
        ties = z[1:] == z[:-1]  # a stable sort: equal depths keep the Gaussians' order, on any CPU
        assert bool((f_g[1:][ties] > f_g[:-1][ties]).all())
        if torch.equal(torch.sort(f_g).values, torch.sort(r_g).values):  # same visible set (no culling-edge flip)
            # in the reference's depths too the numba order is sorted, up to rounding (near-equal depths may swap
            # where the two projections round differently; where they agree bit for bit the order is the same)
            ref_z = dict(zip(r_g.tolist(), ref[4][ref[0] == b].tolist()))
            zs = np.array([ref_z[g] for g in f_g.tolist()])
            assert (np.diff(zs) >= -1e-5 * np.abs(zs[1:])).all()
            if torch.equal(z, ref[4][ref[0] == b]):
                assert torch.equal(f_g, r_g)


def test_renders_match_the_torch_projection(office):
    scene, cam, poses = office
    ch = torch.as_tensor(np.random.default_rng(3).normal(size=(scene.num_gaussians, 1)), dtype=torch.float32)
    fast = TorchSplatRenderer(scene, cam, RenderParams())
    ref = TorchSplatRenderer(scene, cam, RenderParams())
    ref._project_fn = ref._project  # the torch projection, the same numba binning and compositing
    out, expected = fast.render(poses[:8], ch), ref.render(poses[:8], ch)
    assert expected.alpha.mean() > 0.9
    for key in ("rgb", "depth", "alpha", "channels"):
        a, e = getattr(out, key).numpy(), getattr(expected, key).numpy()
        off = (np.abs(a - e) > 1e-5 * np.maximum(1.0, np.abs(e))).reshape(*a.shape[:3], -1).any(-1)  # per pixel
        assert off.mean() <= 5e-3 and float(np.abs(a - e).max()) <= 0.1, (key, off.sum(), np.abs(a - e).max())


@pytest.mark.parametrize("sh_degree", [0, 2])
def test_random_scene_with_view_dependent_colour(sh_degree):
    scene = random_scene(400, seed=7, sh_degree=sh_degree)
    poses = torch.eye(4).repeat(3, 1, 1)
    poses[:, :3, 3] = torch.tensor([[0.0, 0.0, 0.0], [0.3, -0.2, 0.5], [-0.4, 0.1, -0.3]])
    fast = TorchSplatRenderer(scene, CAM, RenderParams())
    ref = TorchSplatRenderer(scene, CAM, RenderParams())
    ref._project_fn = ref._project
    ch = torch.as_tensor(np.random.default_rng(4).normal(size=(scene.num_gaussians, 2)), dtype=torch.float32)
    out, expected = fast.render(poses, ch), ref.render(poses, ch)
    assert float(expected.alpha.max()) > 0.5
    assert_outputs_close(out, expected)


def test_nothing_in_view_renders_the_background(office):
    """A camera outside the room looking away sees nothing: the kernel returns no pairs and the render is empty."""
    scene, cam, _ = office
    r = TorchSplatRenderer(scene, cam, RenderParams(background=[0.2, 0.3, 0.4]))
    far = random_poses(cam, 2, scene.bounds_min, scene.bounds_max, seed=1)
    far[:, :3, 3] += torch.tensor([0.0, 0.0, -500.0])  # 500 m above the ceiling (z down) ...
    far[:, :3, :3] = torch.tensor([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # ... looking up
    assert r._project_numba(far) is None
    out = r.render(far)
    assert float(out.alpha.max()) == 0.0
    np.testing.assert_allclose(out.rgb.numpy(), np.broadcast_to([0.2, 0.3, 0.4], out.rgb.shape), atol=1e-7)


def test_torch_compositor_keeps_the_torch_projection(office):
    scene, cam, _ = office
    r = TorchSplatRenderer(scene, cam, RenderParams(cpu_compositor="torch"))
    assert r._project_fn == r._project and r._numba_bin is None
