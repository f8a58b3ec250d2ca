"""TorchSplatRenderer against closed forms, a plain per-pixel reference, and the frame conventions."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from singer_core.errors import ConfigError, RenderError
from singer_core.geometry import quat_from_euler, quat_to_rotmat
from singer_core.render import CameraParams, RenderParams, TorchSplatRenderer, make_renderer
from singer_core.render.sh_eval import SH_C1, sh_to_rgb
from singer_core.scene.gaussian_scene import GaussianScene, rgb_to_sh_dc
from tests.configs import load_group

CAM = CameraParams(width=65, height=49, hfov_deg=90.0, near=0.05, far=100.0)  # fx = 32.5, centre (32.5, 24.5)
EYE = torch.eye(4)[None]  # camera at the world origin looking along world +z


def make_scene(means, scales, opacities, rgb=None, quats=None, sh=None) -> GaussianScene:
    """Synthetic scene from per-Gaussian arrays (scales: [N, 3] std devs in m; quats xyzw)."""
    means = np.asarray(means, np.float32).reshape(-1, 3)
    n = len(means)
    if sh is None:
        rgb = np.broadcast_to(np.asarray(rgb if rgb is not None else [1.0, 1.0, 1.0], np.float32), (n, 3))
        sh = rgb_to_sh_dc(rgb)[:, None, :]
    quats = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)) if quats is None else quats
    ids = np.zeros(n, np.int32)
    return GaussianScene(
        name="synthetic",
        means=means,
        quats=np.asarray(quats, np.float32),
        log_scales=np.log(np.broadcast_to(np.asarray(scales, np.float32), (n, 3))).astype(np.float32),
        opacities=np.broadcast_to(np.asarray(opacities, np.float32), (n,)).copy(),
        sh=np.asarray(sh, np.float32),
        object_ids=ids,
        objects=GaussianScene.summarise_objects(means, ids, ["thing"]),
        bounds_min=np.full(3, -10.0),
        bounds_max=np.full(3, 10.0),
    )


def random_scene(n: int, seed: int, sh_degree: int = 0) -> GaussianScene:
    rng = np.random.default_rng(seed)
    means = rng.uniform([-2, -1.5, 2], [2, 1.5, 6], (n, 3))
    q = rng.normal(size=(n, 4))
    sh = rng.normal(0, 0.4, (n, (sh_degree + 1) ** 2, 3))
    quats = q / np.linalg.norm(q, axis=1, keepdims=True)
    return make_scene(means, rng.uniform(0.03, 0.4, (n, 3)), rng.uniform(0.05, 1.0, n), quats=quats, sh=sh)


def reference_render(scene: GaussianScene, cam: CameraParams, world_from_camera: np.ndarray, p: RenderParams):
    """Plain float64 EWA splatting: every Gaussian at every pixel, front to back, gsplat's rules."""
    r_wc, t_wc = world_from_camera[:3, :3], world_from_camera[:3, 3]
    pc = (scene.means - t_wc) @ r_wc
    rot = quat_to_rotmat(scene.quats)
    cov = rot @ (np.exp(2 * scene.log_scales)[:, :, None] * rot.transpose(0, 2, 1))
    py, px = np.mgrid[0 : cam.height, 0 : cam.width] + 0.5
    rgb_acc = np.zeros((cam.height, cam.width, 3))
    depth_acc = np.zeros((cam.height, cam.width))
    trans = np.ones((cam.height, cam.width))
    done = np.zeros((cam.height, cam.width), bool)
    for i in np.argsort(pc[:, 2]):
        x, y, z = pc[i]
        if z <= max(cam.near, p.near_plane) or z >= cam.far:
            continue
        jac = np.array([[cam.fx / z, 0, -cam.fx * x / z**2], [0, cam.fy / z, -cam.fy * y / z**2]])
        c2 = jac @ r_wc.T @ cov[i] @ r_wc @ jac.T + p.eps2d * np.eye(2)
        d = np.stack([px - (cam.fx * x / z + cam.cx), py - (cam.fy * y / z + cam.cy)], -1)
        power = 0.5 * np.einsum("hwi,ij,hwj->hw", d, np.linalg.inv(c2), d)
        alpha = np.minimum(p.alpha_max, scene.opacities[i] * np.exp(-power))
        view = torch.tensor(scene.means[i] - t_wc)
        colour = sh_to_rgb(scene.sh_degree, torch.tensor(scene.sh[i], dtype=torch.float64), view).numpy()
        use = (alpha >= p.alpha_min) & ~done
        nxt = trans * (1 - alpha)
        stop = use & (nxt <= p.transmittance_min)
        done |= stop
        use &= ~stop
        w = np.where(use, alpha * trans, 0.0)
        rgb_acc += w[..., None] * colour
        depth_acc += w * z
        trans = np.where(use, nxt, trans)
    alpha = 1 - trans
    rgb = np.clip(rgb_acc + trans[..., None] * np.asarray(p.background), 0.0, 1.0)
    return rgb, depth_acc / np.maximum(alpha, 1e-10), alpha


# --- closed forms ---------------------------------------------------------------------------
def test_single_gaussian_projects_to_centre_with_peak_alpha_equal_to_opacity():
    scene = make_scene([[0.0, 0.0, 4.0]], [[0.1, 0.1, 0.1]], [0.7], rgb=[0.2, 0.6, 1.0])
    out = TorchSplatRenderer(scene, CAM, RenderParams()).render(EYE)
    alpha = out.alpha[0].numpy()
    assert np.unravel_index(alpha.argmax(), alpha.shape) == (24, 32)  # pixel centre (32.5, 24.5) = (cx, cy)
    assert alpha.max() == pytest.approx(0.7, abs=1e-6)
    np.testing.assert_allclose(out.rgb[0, 24, 32].numpy(), 0.7 * np.array([0.2, 0.6, 1.0]), atol=1e-5)
    assert out.depth[0, 24, 32].item() == pytest.approx(4.0, abs=1e-5)


@pytest.mark.parametrize("tile_size", [4, 16])
def test_isotropic_footprint_matches_closed_form(tile_size):
    d, sigma, opacity = 3.0, 0.15, 0.9
    scene = make_scene([[0.0, 0.0, d]], [[sigma] * 3], [opacity])
    p = RenderParams(tile_size=tile_size)
    alpha = TorchSplatRenderer(scene, CAM, p).render(EYE).alpha[0].numpy()
    py, px = np.mgrid[0 : CAM.height, 0 : CAM.width] + 0.5
    s2 = (CAM.fx * sigma / d) ** 2 + p.eps2d  # on the axis the EWA covariance is exactly (fx sigma / d)^2 I
    expected = opacity * np.exp(-0.5 * ((px - CAM.cx) ** 2 + (py - CAM.cy) ** 2) / s2)
    expected[expected < p.alpha_min] = 0.0
    np.testing.assert_allclose(alpha, expected, atol=2e-6)


def test_anisotropic_off_axis_footprint_matches_ewa():
    q = quat_from_euler(0.3, -0.5, 0.9)
    mean = np.array([0.6, -0.4, 3.5])
    scene = make_scene([mean], [[0.3, 0.05, 0.12]], [0.8], quats=q[None])
    p = RenderParams()
    alpha = TorchSplatRenderer(scene, CAM, p).render(EYE).alpha[0].numpy()
    x, y, z = mean
    jac = np.array([[CAM.fx / z, 0, -CAM.fx * x / z**2], [0, CAM.fy / z, -CAM.fy * y / z**2]])
    rot = quat_to_rotmat(q)
    cov2 = jac @ rot @ np.diag([0.3, 0.05, 0.12]) ** 2 @ rot.T @ jac.T + p.eps2d * np.eye(2)
    py, px = np.mgrid[0 : CAM.height, 0 : CAM.width] + 0.5
    dlt = np.stack([px - (CAM.fx * x / z + CAM.cx), py - (CAM.fy * y / z + CAM.cy)], -1)
    expected = 0.8 * np.exp(-0.5 * np.einsum("hwi,ij,hwj->hw", dlt, np.linalg.inv(cov2), dlt))
    expected[expected < p.alpha_min] = 0.0
    np.testing.assert_allclose(alpha, expected, atol=1e-5)


def test_near_opaque_gaussian_hides_far_one_in_any_array_order():
    means, scales = [[0, 0, 2.0], [0, 0, 4.0]], [[0.5] * 3, [0.8] * 3]
    rgbs = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    images = []
    for order in ([0, 1], [1, 0]):
        sh = rgb_to_sh_dc(np.array(rgbs)[order])[:, None]
        scene = make_scene(np.array(means)[order], np.array(scales)[order], [0.99, 0.99], sh=sh)
        images.append(TorchSplatRenderer(scene, CAM, RenderParams()).render(EYE).rgb[0].numpy())
    np.testing.assert_allclose(images[0], images[1], atol=1e-6)
    centre = images[0][24, 32]
    assert centre[0] > 0.95 and centre[2] < 0.02


def _wall(distance: float, spacing: float = 0.1):
    """Flat Gaussians tiling the plane x = distance (world), seen by a level drone at the origin facing +x."""
    ys, zs = np.meshgrid(np.arange(-4, 4, spacing), np.arange(-3, 3, spacing))
    means = np.stack([np.full(ys.size, distance), ys.ravel(), zs.ravel()], 1)
    return make_scene(means, [[0.01, spacing, spacing]], [0.9], rgb=[0.3, 0.5, 0.7])


def _level_pose(cam: CameraParams, yaw: float = 0.0, position=(0.0, 0.0, 0.0)) -> torch.Tensor:
    q = quat_from_euler(0.0, 0.0, yaw)
    return torch.as_tensor(cam.world_from_camera(np.array([position]), q[None]), dtype=torch.float32)


def test_wall_depth_equals_distance_and_channels_scale_with_alpha():
    cam = CameraParams(width=48, height=32, hfov_deg=80.0, near=0.05, far=50.0, offset=[0.1, 0.0, 0.0])
    distance = 2.1
    scene = _wall(distance + 0.1)
    ch_value = torch.tensor([0.25, -1.5])
    p = RenderParams(background=[1.0, 1.0, 1.0])
    out = TorchSplatRenderer(scene, cam, p).render(_level_pose(cam), ch_value.expand(scene.num_gaussians, 2))
    assert out.alpha.min() > 0.99
    np.testing.assert_allclose(out.depth.numpy(), distance, atol=1e-4)
    np.testing.assert_allclose(out.channels.numpy(), out.alpha[..., None].numpy() * ch_value.numpy(), atol=1e-5)
    a = out.alpha[..., None].numpy()
    np.testing.assert_allclose(out.rgb.numpy(), a * np.array([0.3, 0.5, 0.7]) + (1 - a) * 1.0, atol=1e-5)
    assert out.channels.shape == (1, 32, 48, 2) and out.rgb.shape == (1, 32, 48, 3)


def test_channels_are_not_background_composited():
    scene = make_scene([[0.0, 0.0, 3.0]], [[0.1] * 3], [0.5])
    out = TorchSplatRenderer(scene, CAM, RenderParams(background=[1.0, 0.0, 1.0])).render(EYE, torch.ones(1, 1))
    assert out.channels[0, 0, 0, 0].item() == 0.0 and out.alpha[0, 0, 0].item() == 0.0
    np.testing.assert_allclose(out.rgb[0, 0, 0].numpy(), [1.0, 0.0, 1.0])
    assert out.depth[0, 0, 0].item() == 0.0


# --- agreement with the plain reference ---------------------------------------------------------
@pytest.mark.parametrize(("tile_size", "sh_degree"), [(4, 0), (16, 2), (8, 3)])
def test_matches_plain_per_pixel_reference(tile_size, sh_degree):
    cam = CameraParams(width=40, height=28, hfov_deg=75.0, near=0.05, far=100.0)
    scene = random_scene(80, seed=tile_size, sh_degree=sh_degree)
    p = RenderParams(tile_size=tile_size, background=[0.1, 0.2, 0.3])
    pose = torch.as_tensor(np.eye(4), dtype=torch.float32)
    pose[:3, 3] = torch.tensor([0.2, -0.1, 0.3])
    out = TorchSplatRenderer(scene, cam, p).render(pose[None])
    rgb, depth, alpha = reference_render(scene, cam, pose.double().numpy(), p)
    np.testing.assert_allclose(out.alpha[0].numpy(), alpha, atol=2e-5)
    np.testing.assert_allclose(out.rgb[0].numpy(), rgb, atol=2e-5)
    sel = alpha > 0.05
    np.testing.assert_allclose(out.depth[0].numpy()[sel], depth[sel], rtol=1e-4)


def test_batched_render_equals_per_pose_renders():
    scene = random_scene(300, seed=3, sh_degree=1)
    rng = np.random.default_rng(0)
    poses = np.tile(np.eye(4), (5, 1, 1))
    poses[:, :3, :3] = quat_to_rotmat(quat_from_euler(*rng.normal(0, 0.2, (3, 5))))
    poses[:, :3, 3] = rng.normal(0, 0.3, (5, 3))
    poses = torch.as_tensor(poses, dtype=torch.float32)
    ch = torch.as_tensor(rng.normal(size=(scene.num_gaussians, 3)), dtype=torch.float32)
    r = TorchSplatRenderer(scene, CAM, RenderParams(max_batch=2))
    batched = r.render(poses, ch)
    for i in range(5):
        single = r.render(poses[i : i + 1], ch)
        for key in ("rgb", "depth", "alpha", "channels"):
            np.testing.assert_allclose(getattr(batched, key)[i].numpy(), getattr(single, key)[0].numpy(), atol=1e-5)


# --- frame conventions ------------------------------------------------------------------------
def _peak_uv(out) -> tuple[float, float]:
    a = out.alpha[0].numpy()
    v, u = np.unravel_index(a.argmax(), a.shape)
    return u + 0.5, v + 0.5, a.max()


def test_camera_looks_along_body_x_with_y_right_and_world_up_above():
    cam = CAM
    pose = _level_pose(cam)
    p = RenderParams()

    def render_at(point):
        return TorchSplatRenderer(make_scene([point], [[0.1] * 3], [0.9]), cam, p).render(pose)

    u, v, peak = _peak_uv(render_at([3.0, 0.0, 0.0]))
    assert peak > 0.85 and u == pytest.approx(cam.cx, abs=1) and v == pytest.approx(cam.cy, abs=1)
    u, v, _ = _peak_uv(render_at([3.0, 1.0, 0.0]))  # body +y (right)
    assert u > cam.cx + 5 and v == pytest.approx(cam.cy, abs=1)
    u, v, _ = _peak_uv(render_at([3.0, 0.0, -1.0]))  # world -z is up
    assert v < cam.cy - 5 and u == pytest.approx(cam.cx, abs=1)
    assert render_at([-3.0, 0.0, 0.0]).alpha.max().item() == 0.0  # behind the camera
    # yawing the drone 90 degrees (towards east, world +y) brings a point at +y to the centre
    east = TorchSplatRenderer(make_scene([[0.0, 3.0, 0.0]], [[0.1] * 3], [0.9]), cam, p)
    u, v, peak = _peak_uv(east.render(_level_pose(cam, math.pi / 2)))
    assert peak > 0.85 and u == pytest.approx(cam.cx, abs=1)


def test_sh_degree_one_colour_follows_view_direction():
    coeffs = np.zeros((1, 4, 3), np.float32)
    coeffs[0, 1:, :] = [[0.8, 0.0, 0.0], [0.0, 0.8, 0.0], [0.0, 0.0, 0.8]]  # Y_1 ~ -y, Y_2 ~ z, Y_3 ~ -x
    mean = np.array([1.0, 0.5, -0.2])
    scene = make_scene([mean], [[0.2] * 3], [0.95], sh=coeffs)
    cam = CameraParams(width=33, height=33, hfov_deg=60.0, near=0.05, far=50.0)
    colours = []
    for eye in (np.array([-2.0, 0.5, -0.2]), np.array([1.0, 3.5, -0.2]), np.array([1.0, 0.5, -3.2])):
        fwd = (mean - eye) / np.linalg.norm(mean - eye)
        right = np.cross([0.0, 0.0, 1.0] if abs(fwd[2]) < 0.9 else [1.0, 0.0, 0.0], fwd)
        right /= np.linalg.norm(right)
        pose = np.eye(4)
        pose[:3, :3] = np.stack([right, np.cross(fwd, right), fwd], 1)  # camera x, y, z in world
        pose[:3, 3] = eye
        out = TorchSplatRenderer(scene, cam, RenderParams()).render(torch.as_tensor(pose, dtype=torch.float32)[None])
        rgb = out.rgb[0, 16, 16].numpy() / out.alpha[0, 16, 16].item()
        x, y, z = fwd
        expected = np.maximum(0.5 + SH_C1 * 0.8 * np.array([-y, z, -x]), 0.0)
        np.testing.assert_allclose(rgb, expected, atol=1e-4)
        colours.append(rgb)
    assert np.abs(colours[0] - colours[1]).max() > 0.3


def test_sh_eval_matches_gsplat_reference_for_degrees_0_to_3():
    ref = pytest.importorskip("gsplat.cuda._torch_impl")
    gen = torch.Generator().manual_seed(0)
    dirs = torch.randn(50, 3, generator=gen)
    coeffs = torch.randn(50, 16, 3, generator=gen)
    for degree in range(4):
        expected = ref._spherical_harmonics(degree, dirs, coeffs)
        got = sh_to_rgb(degree, coeffs, dirs) - 0.5
        torch.testing.assert_close(got.clamp_min(-0.5), expected.clamp_min(-0.5), atol=1e-5, rtol=1e-5)


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cpu_and_cuda_agree():
    scene = random_scene(400, seed=5, sh_degree=3)
    poses = torch.eye(4).repeat(3, 1, 1)
    poses[:, :3, 3] = torch.tensor([[0.0, 0.0, 0.0], [0.3, -0.2, 0.5], [-0.4, 0.1, -0.3]])
    ch = torch.rand(scene.num_gaussians, 2)
    cpu = TorchSplatRenderer(scene, CAM, RenderParams()).render(poses, ch)
    gpu = TorchSplatRenderer(scene, CAM, RenderParams(), device="cuda").render(poses.cuda(), ch.cuda())
    for key in ("rgb", "depth", "alpha", "channels"):
        np.testing.assert_allclose(getattr(gpu, key).cpu().numpy(), getattr(cpu, key).numpy(), atol=1e-4)


# --- configuration and errors ---------------------------------------------------------------
@pytest.mark.parametrize("name", ["torch", "gsplat"])
def test_render_yaml_loads_into_params(name):
    params = load_group(RenderParams, f"render/{name}")
    assert isinstance(params, RenderParams) and params.backend == name


@pytest.mark.parametrize("name", ["reference", "policy"])
def test_camera_yaml_loads_into_camera_params(name):
    cam = load_group(CameraParams, f"camera/{name}")
    assert isinstance(cam, CameraParams) and cam.width / cam.height == pytest.approx(16 / 9)


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"backend": "vulkan"}, "render.backend"),
        ({"tile_size": 0}, "render.tile_size"),
        ({"alpha_min": 0.5, "alpha_max": 0.4}, "render.alpha_min"),
        ({"background": [0.0, 2.0, 0.0]}, "render.background"),
        ({"max_batch": 0}, "render.max_batch"),
        ({"near_plane": 0.0}, "render.near_plane"),
    ],
)
def test_bad_render_params_name_the_key(kwargs, key):
    with pytest.raises(ConfigError, match=key):
        RenderParams(**kwargs)


def test_bad_inputs_raise_render_error():
    r = TorchSplatRenderer(make_scene([[0, 0, 3.0]], [[0.1] * 3], [0.5]), CAM, RenderParams())
    with pytest.raises(RenderError, match="world_from_camera"):
        r.render(torch.eye(4))
    with pytest.raises(RenderError, match="channels"):
        r.render(EYE, torch.ones(2, 1))


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the message on machines without CUDA")
def test_gsplat_backend_without_cuda_says_what_to_do():
    scene = make_scene([[0, 0, 3.0]], [[0.1] * 3], [0.5])
    with pytest.raises(RenderError, match="render.backend=gsplat needs a CUDA device.*use render.backend=torch"):
        make_renderer(scene, CAM, RenderParams(backend="gsplat", tile_size=16), "cpu")
    with pytest.raises(RenderError, match="needs CUDA"):
        TorchSplatRenderer(scene, CAM, RenderParams(), device="cuda")
