"""The numba CPU compositor against the dense torch compositor it replaces on CPU (its reference).

Tolerance: 1e-5 absolute on rgb, alpha and channels, 1e-5 relative (+1e-6 absolute) on depth. Both compute every pixel's
terms in float32 with the same operations; what differs is exp (libm vs SLEEF, ~1 ulp) and the order of
the feature sums, so observed differences are ~5e-7 (rgb) and ~6e-6 m (depth of a few metres).
"""

from __future__ import annotations

from pathlib import Path

import numba
import numpy as np
import pytest
import torch

from singer_core.errors import ConfigError
from singer_core.geometry import quat_from_euler
from singer_core.render import CameraParams, RenderParams, TorchSplatRenderer, cpu_composite
from singer_core.scene.gaussian_scene import rgb_to_sh_dc
from tests.configs import load_group
from tests.render.test_torch_backend import CAM, make_scene, random_scene

CONF = Path(__file__).resolve().parents[2] / "conf"
KEYS = ("rgb", "depth", "alpha", "channels")


def renderers(scene, cam, **kwargs) -> tuple[TorchSplatRenderer, TorchSplatRenderer]:
    """(numba, torch) compositors on CPU, otherwise the same parameters."""
    return (
        TorchSplatRenderer(scene, cam, RenderParams(cpu_compositor="numba", **kwargs)),
        TorchSplatRenderer(scene, cam, RenderParams(cpu_compositor="torch", **kwargs)),
    )


def assert_outputs_close(a, b) -> None:
    for key in ("rgb", "alpha", "channels"):
        np.testing.assert_allclose(getattr(a, key).numpy(), getattr(b, key).numpy(), rtol=0, atol=1e-5, err_msg=key)
    np.testing.assert_allclose(a.depth.numpy(), b.depth.numpy(), rtol=1e-5, atol=1e-6, err_msg="depth")


def assert_outputs_equal(a, b, i: int, j: int) -> None:
    for key in KEYS:
        assert torch.equal(getattr(a, key)[i], getattr(b, key)[j]), key


def random_poses(cam: CameraParams, n: int, lo, hi, seed: int) -> torch.Tensor:
    """[n, 4, 4] world-from-camera of level-ish drones in the middle of the box [lo, hi], any yaw."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    pos = lo + (0.2 + 0.6 * rng.random((n, 3))) * (hi - lo)
    quat = quat_from_euler(rng.normal(0, 0.1, n), rng.normal(0, 0.1, n), rng.uniform(-np.pi, np.pi, n))
    return torch.as_tensor(cam.world_from_camera(pos, quat), dtype=torch.float32)


# --- parity with the torch compositor -----------------------------------------------------------
# 12 and 64 px tiles: several 64-pixel blocks a tile, the last of a 12 px tile short
@pytest.mark.parametrize(("tile_size", "sh_degree"), [(4, 1), (16, 0), (5, 2), (12, 0), (64, 1)])
def test_matches_torch_compositor_on_random_scene(tile_size, sh_degree):
    scene = random_scene(400, seed=tile_size, sh_degree=sh_degree)
    poses = torch.eye(4).repeat(3, 1, 1)
    poses[:, :3, 3] = torch.tensor([[0.0, 0.0, 0.0], [0.3, -0.2, 0.5], [-0.4, 0.1, -0.3]])
    ch = torch.as_tensor(np.random.default_rng(1).normal(size=(scene.num_gaussians, 2)), dtype=torch.float32)
    fast, ref = renderers(scene, CAM, tile_size=tile_size, background=[0.1, 0.2, 0.3])
    assert fast._composite_fn == fast._composite_numba and ref._composite_fn == ref._composite
    assert_outputs_close(fast.render(poses, ch), ref.render(poses, ch))


def test_matches_torch_compositor_on_office(office):
    scene, cam, poses = office
    ch = torch.as_tensor(np.random.default_rng(2).normal(size=(scene.num_gaussians, 1)), dtype=torch.float32)
    fast, ref = renderers(scene, cam)
    # the same projected pairs into both compositors: the torch projection's matrix products round differently on
    # some CPUs (AVX-512), and that is the projection tests' business (test_numba_projection.py)
    ref._project_fn = fast._project_numba
    out, expected = fast.render(poses[:4], ch), ref.render(poses[:4], ch)
    assert expected.alpha.mean() > 0.9  # indoors: nearly every pixel saturates, so pixels do stop early
    assert_outputs_close(out, expected)


@pytest.mark.parametrize("tile_size", [4, 5, 16])
def test_counting_sort_bins_exactly_as_the_stable_sort(office, tile_size):
    """The numba binning (a counting sort by tile key) gives the torch path's stable sort bit for bit: the same
    pairs in the same (camera, tile, depth) order, so renders do not change."""
    scene, cam, poses = office
    fast = TorchSplatRenderer(scene, cam, RenderParams(tile_size=tile_size))
    assert fast._numba_bin is not None
    proj = fast._project(poses[:6])
    bidx, u, v, rx, ry = proj[0], proj[2], proj[3], proj[6], proj[7]
    row, key = fast._bin(bidx, u, v, rx, ry)
    fast._numba_bin = None  # the torch path: repeat_interleave + stable radix sort
    ref_row, ref_key = fast._bin(bidx, u, v, rx, ry)
    assert len(row) > 50_000 and torch.equal(row, ref_row) and torch.equal(key.to(torch.int64), ref_key.to(torch.int64))
    assert bool((key[1:] >= key[:-1]).all())


def test_channels_only_gives_the_same_channels(office):
    """channels_only (what the semantic field renders) composites one feature instead of six: the same channel
    values bit for bit on the numba path (each feature is its own sum), to rounding on the dense torch one."""
    scene, cam, poses = office
    ch = torch.rand(scene.num_gaussians, 1, generator=torch.Generator().manual_seed(3))
    fast, ref = renderers(scene, cam)
    ref._project_fn = fast._project_numba  # the same pairs into both compositors (see the test above)
    only, full = fast.render(poses[:5], ch, channels_only=True), fast.render(poses[:5], ch)
    assert only.rgb is None and only.depth is None and only.alpha is None and only.channels.shape == (5, *full.channels.shape[1:])
    assert torch.equal(only.channels, full.channels) and float(full.channels.std()) > 0.01
    np.testing.assert_allclose(ref.render(poses[:5], ch, channels_only=True).channels.numpy(), full.channels.numpy(),
                               rtol=0, atol=1e-5)
    assert fast.render(poses[:2], None, channels_only=True).rgb is not None  # nothing to render alone: everything


# --- determinism ----------------------------------------------------------------------------------
def test_batch_size_does_not_change_a_bit(office):
    scene, cam, poses = office
    ch = torch.rand(scene.num_gaussians, 2, generator=torch.Generator().manual_seed(0))
    r = TorchSplatRenderer(scene, cam, RenderParams(cpu_compositor="numba", max_batch=16))
    alone = [r.render(poses[i : i + 1], ch) for i in range(len(poses))]
    five, sixteen = r.render(poses[:5], ch), r.render(poses, ch)
    for i in range(len(poses)):
        if i < 5:
            assert_outputs_equal(five, alone[i], i, 0)
        assert_outputs_equal(sixteen, alone[i], i, 0)


def test_torch_compositor_batches_agree_to_rounding(office):
    """The torch compositor's padded bmm sums depend on the batch, but only by rounding: the depth sort is
    stable, so Gaussians at equal depth no longer swap places between batch sizes (that cost 1e-3 here)."""
    scene, cam, poses = office
    r = TorchSplatRenderer(scene, cam, RenderParams(cpu_compositor="torch", max_batch=16))
    sixteen = r.render(poses)
    for i in range(len(poses)):
        alone = r.render(poses[i : i + 1])
        for key in ("rgb", "alpha"):
            np.testing.assert_allclose(getattr(sixteen, key)[i].numpy(), getattr(alone, key)[0].numpy(), atol=1e-5)


def test_parallel_kernel_equals_serial_kernel(office):
    scene, cam, poses = office
    r = TorchSplatRenderer(scene, cam, RenderParams())
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        serial = r.render(poses[:4])
        torch.set_num_threads(2)  # prange kernel (under the process lock), even on a 1-core box
        parallel = r.render(poses[:4])
    finally:
        torch.set_num_threads(threads)
    for i in range(4):
        for key in ("rgb", "depth", "alpha"):
            assert torch.equal(getattr(serial, key)[i], getattr(parallel, key)[i]), key


# --- early termination ------------------------------------------------------------------------------
def test_nothing_behind_an_opaque_wall_leaks_through():
    """A near-uniform blue wall (one huge flat Gaussian, alpha ~0.995) leaves T ~5e-3 at every pixel; the
    opaque red wall behind it would take T to ~5e-6 < transmittance_min, so every pixel stops there and
    the image equals the blue wall's alone, although composited the red would add ~5e-3 everywhere."""
    means = [[2.0, 0.0, 0.0], [3.0, 0.0, 0.0]]
    scales = [[0.01, 50.0, 50.0], [0.01, 50.0, 50.0]]
    sh = rgb_to_sh_dc(np.array([[0.1, 0.2, 0.9], [1.0, 0.0, 0.0]]))[:, None, :]
    opacities = [0.995, 0.999]
    cam = CameraParams(width=48, height=32, hfov_deg=80.0, near=0.05, far=50.0)
    level = np.array([[0.0, 0.0, 0.0, 1.0]])  # xyzw: camera along world +x
    pose = torch.as_tensor(cam.world_from_camera(np.zeros((1, 3)), level), dtype=torch.float32)

    def render(sel: slice, compositor: str = "numba"):
        scene = make_scene(means[sel], scales[sel], opacities[sel], sh=sh[sel])
        return TorchSplatRenderer(scene, cam, RenderParams(cpu_compositor=compositor)).render(pose)

    blue, red, both = render(slice(0, 1)), render(slice(1, 2)), render(slice(None))
    assert red.alpha.min() > 0.99 and (1.0 - blue.alpha).min() > 1e-3  # the red would show through the blue
    for key in ("rgb", "depth", "alpha"):
        np.testing.assert_allclose(getattr(both, key).numpy(), getattr(blue, key).numpy(), rtol=0, atol=1e-6)
    assert both.rgb[..., 0].max() < 0.11
    np.testing.assert_allclose(both.rgb.numpy(), render(slice(None), "torch").rgb.numpy(), rtol=0, atol=1e-5)


# --- configuration and the on-disk cache ------------------------------------------------------------
def test_bad_cpu_compositor_names_the_key():
    with pytest.raises(ConfigError, match=r"render\.cpu_compositor must be one of \['numba', 'torch'\], got 'cuda'"):
        RenderParams(cpu_compositor="cuda")


def test_torch_yaml_selects_numba():
    assert load_group(RenderParams, "render/torch").cpu_compositor == "numba"


def test_no_writable_cache_dir_falls_back_to_uncached_jit(monkeypatch):
    """With the source tree and numba's user-wide cache dir both read-only numba raises at decoration
    time; the kernels then compile uncached, with a warning, instead of failing the import."""

    def read_only(self):
        raise PermissionError(13, "Read-only file system", self.get_cache_path())

    monkeypatch.setattr(numba.core.caching._CacheLocator, "ensure_cache_path", read_only)

    def twice(x):
        return 2 * x

    with pytest.warns(UserWarning, match="on-disk cache unavailable"):
        fn = cpu_composite._jit(nogil=True)(twice)
    assert fn(21) == 42
