"""The perception factory: backend choice, render camera, and the batched render + perceive loop."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from singer_core.perception.factory import make_backend, perceive_sequences, render_camera
from singer_core.perception.semantic_field import PerceptionParams, SemanticFieldBackend
from singer_core.render import RenderOutput, RenderParams, make_renderer
from singer_core.render.camera import CameraParams
from singer_core.scene.gaussian_scene import GaussianScene


def box_scene() -> GaussianScene:
    """A grey floor and a red box 2 m ahead of the origin (world z down)."""
    g = np.arange(-3, 3, 0.3)
    fx, fy = np.meshgrid(g, g)
    floor = np.stack([fx.ravel() + 2, fy.ravel(), np.zeros(fx.size)], 1)
    b = np.arange(-0.3, 0.31, 0.15)
    bx, by, bz = np.meshgrid(b, b, b)
    box = np.stack([bx.ravel() + 2.0, by.ravel(), bz.ravel() - 1.0], 1)
    means = np.concatenate([floor, box]).astype(np.float32)
    ids = np.concatenate([np.zeros(len(floor)), np.ones(len(box))]).astype(np.int32)
    rgb = np.array([[0.5, 0.5, 0.5], [0.9, 0.1, 0.1]])[ids]
    n = len(means)
    return GaussianScene(
        name="box", means=means, quats=np.tile([0, 0, 0, 1.0], (n, 1)).astype(np.float32),
        log_scales=np.full((n, 3), np.log(0.12), np.float32), opacities=np.full(n, 0.9, np.float32),
        sh=((rgb - 0.5) / 0.28209479177387814).astype(np.float32)[:, None], object_ids=ids,
        objects=GaussianScene.summarise_objects(means, ids, ["floor", "red chair"]),
        bounds_min=np.array([-1.0, -3.0, -2.5]), bounds_max=np.array([5.0, 3.0, -0.2]))


def rollout_states(r: int, t: int) -> np.ndarray:
    """[r, t, 10] hovering states 1 m up, slowly turning: position, velocity, quaternion xyzw."""
    x = np.zeros((r, t, 10))
    x[..., 2] = -1.0
    yaw = 0.1 * np.arange(t)[None, :] + 0.2 * np.arange(r)[:, None]
    x[..., 8], x[..., 9] = np.sin(yaw / 2), np.cos(yaw / 2)
    return x


def test_semantic_field_sequences_equal_step_by_step_perception():
    """Scoring every frame of a group at once, then colouring in time order, is the per-step loop."""
    cam, rp = CameraParams(16, 12, 80.0, 0.05, 50.0), RenderParams()
    p = PerceptionParams("semantic_field", "max", 1e-6, 12.0)
    scene, states = box_scene(), rollout_states(3, 4)
    assert render_camera(p, cam) is cam
    backend = make_backend(p, "red chair", (12, 16))
    assert isinstance(backend, SemanticFieldBackend) and backend.inputs == "channels"
    renderer = make_renderer(scene, cam, rp, "cpu")
    sim = torch.as_tensor((scene.object_ids == 1).astype(np.float32))
    images, semantic = perceive_sequences(backend, renderer, cam, states, sim)
    assert images.shape == (3, 4, 3, 12, 16) and semantic.shape == (3, 4, 12, 16) and semantic.max() > 0.5
    g_images, g_semantic = perceive_sequences(backend, renderer, cam, states, sim, poses_per_call=8)  # 2 rollouts per call
    for sl in (slice(0, 2), slice(2, 3)):  # each group as if alone (the renderer's last bits depend on its batch)
        a_images, a_semantic = perceive_sequences(backend, renderer, cam, states[sl], sim)
        assert np.array_equal(g_images[sl], a_images) and np.array_equal(g_semantic[sl], a_semantic)
    flat = states.reshape(-1, 10)
    frames = renderer.render(torch.as_tensor(cam.world_from_camera(flat[:, :3], flat[:, 6:10]), dtype=torch.float32),
                             sim[:, None])
    ch = frames.channels.reshape(3, 4, 12, 16, 1)
    state = backend.reset(3)
    for k in range(4):
        step = RenderOutput(rgb=frames.rgb[:0], depth=frames.depth[:0], alpha=frames.alpha[:0], channels=ch[:, k])
        state, img, raw = backend.perceive(state, step)
        assert np.array_equal(img, images[:, k]) and np.array_equal(raw, semantic[:, k])


def test_data_perceived_at_the_onboard_rate_is_what_the_runtime_sees():
    """perception.data_at_rate: only the steps of the 12 Hz on-board clock are rendered, the others hold the last
    frame, and the images are the very ones `PolicyRuntime` holds when it is flown through the same states."""
    from singer_core.perception.factory import onboard_steps
    from singer_core.policy import PolicyRuntime, RuntimeParams
    from tests.policy.test_svnet import CFG, random_model

    h, w = CFG.image_height, CFG.image_width
    cam, rp = CameraParams(w, h, 80.0, 0.05, 50.0), RenderParams()
    p = PerceptionParams("semantic_field", "max", 1e-6, 12.0, data_at_rate=True)
    scene, states = box_scene(), rollout_states(2, 20)
    t = (np.arange(20) * 0.05).astype(np.float32)  # as rollouts.npz stores it
    due = onboard_steps(t, p.rate_hz)
    assert due[0] and due.sum() == 12 and set(np.diff(np.flatnonzero(due)).tolist()) == {1, 2}  # 1 s at 12 Hz
    assert np.array_equal(onboard_steps(t + 3.0, p.rate_hz), due)  # the clock starts at the window's first step
    backend, renderer = make_backend(p, "red chair", (h, w)), make_renderer(scene, cam, rp, "cpu")
    sim = torch.as_tensor((scene.object_ids == 1).astype(np.float32))
    images, semantic = perceive_sequences(backend, renderer, cam, states, sim, due=due)
    _, every = perceive_sequences(backend, renderer, cam, states, sim)
    np.testing.assert_allclose(semantic[:, due], every[:, due], atol=1e-6)  # the same views, rendered in other batches
    held = np.flatnonzero(~due)
    assert np.array_equal(images[:, held], images[:, held - 1]) and np.array_equal(semantic[:, held], semantic[:, held - 1])
    assert not np.array_equal(semantic[:, 1:][:, due[1:]], semantic[:, :-1][:, due[1:]])  # the drone turns: new views
    rt = PolicyRuntime(random_model(), RuntimeParams(control_hz=20.0, perception_hz=p.rate_hz))
    state = rt.reset(2)
    for k in range(20):  # the runtime is handed a frame every step and takes the ones its clock asks for
        state = rt.observe(state, states[:, k], semantic[:, k], float(t[k]))
        assert np.array_equal(state.image, images[:, k]), k
    with pytest.raises(ValueError, match="step 0 due"):
        perceive_sequences(backend, renderer, cam, states, sim, due=~due)
