"""`singer render`: one observation of a scene from one pose, written as PNGs a person can look at.

semantic.png is what the configured perception backend hands the policy for this frame: the rendered
semantic field, or with ``perception=clipseg`` CLIPSeg's score of the RGB frame rendered at the backend's
resolution; either through the backend's own normaliser and turbo map. CLIPSeg's weights (and ONNX export)
are checked before any work, by the same function `singer generate` uses, so both fail with the same line.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import torch

from flows.config import SingerConfig
from flows.scenes import get_scene
from singer_core.errors import ConfigError, SingerError
from singer_core.geometry import quat_from_euler, yaw_of
from singer_core.perception.factory import make_backend, render_camera
from singer_core.render import make_renderer
from singer_core.semantics import label_embeddings, locate, make_encoder, query_embedding, query_scores
from singer_core.sim import Simulator, find_viewpoint
from tasks.perception import perceive_inputs


def _pose_state(pose: list[float]) -> np.ndarray:
    if len(pose) != 4:
        raise ConfigError(f"pose must be [x, y, z, yaw_deg] (world metres, z down; degrees), got {list(pose)}")
    x = np.zeros(10)
    x[:3] = pose[:3]
    x[6:10] = quat_from_euler(0.0, 0.0, np.deg2rad(pose[3]))
    return x


def _write_png(path: Path, rgb: np.ndarray) -> None:
    """rgb: [H, W, 3] uint8 (or [H, W] grey)."""
    img = rgb if rgb.ndim == 2 else cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(path), img):
        raise SingerError(f"could not write {path}; check that the folder is writable")


def render_views(cfg: SingerConfig, out: Path) -> dict:
    """Render rgb / depth / semantic heatmap of ``cfg.query`` in ``cfg.scene`` into ``out``."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise SingerError(f"cannot create output folder {out} ({e.strerror}); pass --out to a writable folder") from e
    device = cfg.device
    inputs = perceive_inputs(cfg.camera, cfg.render, cfg.perception, cfg.paths.artifacts)  # CLIPSeg weights first
    perception = inputs["perception"]
    scene = get_scene(cfg.scene, Path(cfg.paths.artifacts))
    encoder = make_encoder(cfg.semantics, device)
    emb = label_embeddings(scene, encoder)
    loc = locate(scene, cfg.query, encoder, cfg.semantics, label_emb=emb)
    sim_channel = query_scores(scene, emb, query_embedding(encoder, cfg.query, cfg.semantics), cfg.semantics,
                               label=loc.label)

    renderer = make_renderer(scene, cfg.camera, cfg.render, device)
    sim = Simulator(scene, cfg.drone, cfg.camera, cfg.sim, renderer=renderer, target=loc.centroid)
    if cfg.pose:
        x0 = _pose_state(cfg.pose)
    else:
        rng = np.random.default_rng(cfg.seed)
        x0 = find_viewpoint(
            scene.opaque_points(cfg.sim.collision_min_opacity), scene.bounds_min, scene.bounds_max, loc.centroid,
            clearance=2 * cfg.drone.radius, distance=(2.0, 4.5), rng=rng, object_points=loc.points,
        )
    state = sim.reset(x0[None])
    info = sim.info(state)
    channels = torch.as_tensor(sim_channel[:, None], dtype=torch.float32, device=device)
    obs = sim.render(state, channels)

    rgb = (obs.rgb[0].clamp(0, 1).cpu().numpy() * 255).round().astype(np.uint8)
    depth = obs.depth[0].cpu().numpy()
    alpha = obs.alpha[0].cpu().numpy()
    valid = alpha > 0.5
    far = float(np.percentile(depth[valid], 98)) if valid.any() else cfg.camera.far
    depth_img = np.where(valid, 255 * (1 - np.clip(depth / max(far, 1e-6), 0, 1)), 0).astype(np.uint8)
    backend = make_backend(perception, cfg.query, (cfg.camera.height, cfg.camera.width), device,
                           weights_digest=inputs["weights_digest"])
    frames = obs
    if backend.inputs == "rgb":  # CLIPSeg scores an RGB frame of the same view at its own resolution
        rgb_renderer = make_renderer(scene, render_camera(perception, cfg.camera), cfg.render, device)
        poses = cfg.camera.world_from_camera(state.x[:, :3], state.x[:, 6:10])
        frames = rgb_renderer.render(torch.as_tensor(poses, dtype=torch.float32), None)
    _, images, _ = backend.perceive(backend.reset(1), frames)
    heat = np.ascontiguousarray(images[0].transpose(1, 2, 0))

    _write_png(out / "rgb.png", rgb)
    _write_png(out / "depth.png", depth_img)
    _write_png(out / "semantic.png", heat)
    summary = {
        "scene": scene.name,
        "query": cfg.query,
        "label": loc.label,
        "perception": perception.backend,
        "centroid": [round(float(v), 3) for v in loc.centroid],
        "pose": [round(float(v), 3) for v in x0[:3]] + [round(float(np.rad2deg(yaw_of(x0[6:10]))), 1)],
        "distance_m": round(float(info.distance[0]), 3),
        "query_in_view": bool(info.in_view[0]),
        "clearance_m": round(float(info.clearance[0]), 3),
        "collided": bool(state.collided[0]),
        "depth_png_far_m": round(far, 3),
        "out": str(out),
    }
    (out / "view.json").write_text(json.dumps(summary, indent=2))
    return summary
