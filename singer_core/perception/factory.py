"""The one place a perception backend is chosen, and the batched render + perceive loop over rollouts.

`perception.backend` picks `SemanticFieldBackend` (the similarity splatted as a channel, the default) or
`CLIPSegBackend` (CLIPSeg on rendered RGB). Both hand out the same kind of policy image (running
normaliser + turbo at the policy camera's resolution); they differ in what must be rendered for them
(`backend.inputs`: "channels" or "rgb") and at which resolution (`render_camera`).
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import torch

from singer_core.perception.clipseg import CLIPSeg, CLIPSegBackend, load_clipseg, make_engine
from singer_core.perception.clock import advance, perception_due
from singer_core.perception.semantic_field import PerceptionParams, SemanticFieldBackend
from singer_core.render.camera import CameraParams


def render_camera(perception: PerceptionParams, camera: CameraParams) -> CameraParams:
    """The camera to render the backend's frames with: the policy camera itself, or for CLIPSeg the same
    view at ``clipseg.render_scale`` times the resolution (its logits come back at the policy's)."""
    if perception.backend != "clipseg":
        return camera
    s = perception.clipseg.render_scale
    return dataclasses.replace(camera, width=camera.width * s, height=camera.height * s)


def make_backend(perception: PerceptionParams, query: str, out_hw: tuple[int, int], device: str = "cpu",
                 clipseg: CLIPSeg | None = None, onnx_path: str | os.PathLike[str] | None = None,
                 weights_digest: str = "") -> SemanticFieldBackend | CLIPSegBackend:
    """The backend ``perception.backend`` names, ready for ``query`` at the policy resolution out_hw (H, W).

    clipseg: an already loaded checkpoint to reuse (loading takes seconds); otherwise it is loaded from
    ``perception.clipseg.weights`` (on CPU when the onnx engine runs the images: only the text tower is used).
    """
    if perception.backend == "semantic_field":
        return SemanticFieldBackend(perception)
    c = perception.clipseg
    model = clipseg or load_clipseg(c.weights, "cpu" if c.engine == "onnx" else device, weights_digest)
    engine = make_engine(c, model, onnx_path, device)
    return CLIPSegBackend(engine, model.encode_query(query), perception.normalizer_obj(), out_hw, c.score, c.batch_size)


def onboard_steps(t: np.ndarray, rate_hz: float) -> np.ndarray:
    """[T] bool: the steps at times t [T] (s, increasing) where the on-board perception clock, started at t[0],
    delivers a frame (`singer_core.perception.clock`, as `PolicyRuntime` and the evaluation use it)."""
    t = np.asarray(t, np.float64) - float(t[0])
    due, nxt = np.zeros(len(t), bool), np.full(1, -np.inf)
    for k, tk in enumerate(t):
        d = perception_due(tk, nxt)
        due[k] = bool(d[0])
        nxt = advance(tk, nxt, d, 1.0 / rate_hz)
    return due


def perceive_sequences(
    backend: SemanticFieldBackend | CLIPSegBackend,
    renderer,
    camera: CameraParams,
    states: np.ndarray,
    similarity: torch.Tensor | None = None,
    poses_per_call: int = 256,
    due: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Render and perceive R rollouts of T steps, one normaliser state per rollout.

    states: [R, T, 10] drone states; camera: the policy camera (output resolution and mount); renderer:
    built with `render_camera(perception, camera)`; similarity: [N] per-Gaussian query score on the
    renderer's device (needed when backend.inputs == "channels"); due: [T] bool, the steps that get a new frame
    (`onboard_steps`; step 0 must be one), the others keep the last one, as the on-board runtime holds its latest
    image; None: every step. All poses of a group of rollouts go to the renderer and the backend's scorer in one
    call (batching is what makes the GPU path fast); the normaliser then runs forward in time inside each rollout,
    over the frames perceived.
    Returns images [R, T, 3, H, W] uint8 and semantic [R, T, H, W] float32 (the backend's raw score).
    """
    r, t = states.shape[:2]
    steps = np.arange(t) if due is None else np.flatnonzero(np.asarray(due, bool))
    if due is not None and (len(due) != t or not len(steps) or steps[0] != 0):
        raise ValueError(f"due must be [T={t}] bool with step 0 due, got shape {np.shape(due)}, first due "
                         f"{steps[0] if len(steps) else None}")
    held = np.maximum.accumulate(np.where(np.isin(np.arange(t), steps), np.arange(t), 0))  # step -> its frame's step
    n = len(steps)
    images = np.empty((r, t, 3, camera.height, camera.width), np.uint8)
    semantic = np.empty((r, t, camera.height, camera.width), np.float32)
    channels = similarity.reshape(-1, 1).to(torch.float32) if backend.inputs == "channels" else None
    group = max(1, poses_per_call // max(n, 1))
    for a in range(0, r, group):
        b = min(r, a + group)
        flat = states[a:b, steps].reshape(-1, states.shape[-1])
        poses = torch.as_tensor(camera.world_from_camera(flat[:, :3], flat[:, 6:10]), dtype=torch.float32)
        frames = renderer.render(poses, channels, channels_only=channels is not None)  # the field reads channels only
        raw = backend.score(frames).reshape(b - a, n, camera.height, camera.width)
        state = backend.reset(b - a)
        for j, k in enumerate(steps):
            state, images[a:b, k] = backend.colorize(state, raw[:, j])
        semantic[a:b, steps] = raw
    if n < t:
        images[:], semantic[:] = images[:, held], semantic[:, held]
    return images, semantic
