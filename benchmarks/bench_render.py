"""Render throughput: the torch backend on CPU (and torch-CUDA / gsplat with their ratio when CUDA is present).

    python -m benchmarks.bench_render                       # 20k-Gaussian random room, policy camera
    python -m benchmarks.bench_render --scene conf/scene/living_room.yaml --batches 1 16
    python -m benchmarks.bench_render --scene conf/scene/office.yaml --threads 1 --compositor torch numba
    python -m benchmarks.bench_render --scene conf/scene/office.yaml --threads 1 --batches 4 --channel-only

Prints ms/frame and frames/s per backend and batch size. Timings are the median of --repeats passes
over --frames poses (after one warm-up pass); on a shared CPU box, compare runs made back to back.
--channel-only renders one per-Gaussian channel alone (`render(..., channels_only=True)`), what the default
perception (the semantic field) renders for every sample of data generation.
The random room (floor, ceiling, four walls, six boxes of flat Gaussians, z down, floor at z = 0) is
also what `benchmarks.gpu_render_parity` renders, so both scripts need nothing but singer_core.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from singer_core.geometry import quat_from_euler, quat_from_rotmat
from singer_core.render import CameraParams, RenderParams, make_renderer
from singer_core.render.params import CPU_COMPOSITORS
from singer_core.scene.gaussian_scene import GaussianScene, rgb_to_sh_dc

CONF = Path(__file__).resolve().parents[1] / "conf"


# --- scenes and poses ---------------------------------------------------------------------
def _surface(rng, n, origin, e1, e2, normal, colour, size):
    """n flat Gaussians on the rectangle origin + a e1 + b e2 (a, b in [0, 1]), thin along normal."""
    ab = rng.random((n, 2))
    means = origin + ab[:, :1] * e1 + ab[:, 1:] * e2
    frame = np.stack([e1 / np.linalg.norm(e1), e2 / np.linalg.norm(e2), normal], axis=1)  # columns
    angle = rng.uniform(0, np.pi, n)
    spin = np.zeros((n, 3, 3))
    spin[:, 0, 0] = spin[:, 1, 1] = np.cos(angle)
    spin[:, 0, 1], spin[:, 1, 0], spin[:, 2, 2] = -np.sin(angle), np.sin(angle), 1.0
    scales = np.stack([rng.uniform(0.5, 1.5, n) * size, rng.uniform(0.5, 1.5, n) * size, np.full(n, 0.01)], 1)
    rgb = np.clip(np.asarray(colour) + rng.normal(0, 0.08, (n, 3)), 0, 1)
    return means, quat_from_rotmat(frame[None] @ spin), scales, rgb


def room_scene(n_gaussians: int = 20_000, sh_degree: int = 0, seed: int = 0, size=(8.0, 6.0, 3.0)) -> GaussianScene:
    """A closed room of about ``n_gaussians`` flat Gaussians: floor, ceiling, four walls and six boxes."""
    rng = np.random.default_rng(seed)
    lx, ly, h = size
    ex, ey, ez = np.eye(3)
    surfaces = [  # origin, e1, e2, normal, colour
        (np.zeros(3), lx * ex, ly * ey, -ez, (0.55, 0.45, 0.35)),
        (-h * ez, lx * ex, ly * ey, ez, (0.9, 0.9, 0.85)),
        (np.zeros(3), lx * ex, -h * ez, ey, (0.7, 0.75, 0.8)),
        (ly * ey, lx * ex, -h * ez, -ey, (0.8, 0.7, 0.6)),
        (np.zeros(3), ly * ey, -h * ez, ex, (0.6, 0.8, 0.6)),
        (lx * ex, ly * ey, -h * ez, -ex, (0.8, 0.6, 0.7)),
    ]
    for _ in range(6):
        c = np.array([rng.uniform(1, lx - 1), rng.uniform(1, ly - 1), 0.0])
        s = rng.uniform(0.3, 0.8, 3)
        col = tuple(rng.uniform(0.1, 0.9, 3))
        lo = c - np.array([0.5 * s[0], 0.5 * s[1], 2 * s[2]])
        surfaces += [
            (lo, s[0] * ex, s[1] * ey, -ez, col),
            (lo, s[0] * ex, 2 * s[2] * ez, -ey, col),
            (lo + s[1] * ey, s[0] * ex, 2 * s[2] * ez, ey, col),
            (lo, s[1] * ey, 2 * s[2] * ez, -ex, col),
            (lo + s[0] * ex, s[1] * ey, 2 * s[2] * ez, ex, col),
        ]
    areas = np.array([np.linalg.norm(np.cross(e1, e2)) for _, e1, e2, _, _ in surfaces])
    counts = np.maximum(1, np.round(n_gaussians * areas / areas.sum())).astype(int)
    spacing = np.sqrt(areas.sum() / n_gaussians)
    parts = [_surface(rng, k, *srf, 0.6 * spacing) for k, srf in zip(counts, surfaces)]
    means, quats, scales, rgb = (np.concatenate(x) for x in zip(*parts))
    n = len(means)
    sh = np.zeros((n, (sh_degree + 1) ** 2, 3), np.float32)
    sh[:, 0] = rgb_to_sh_dc(rgb)
    sh[:, 1:] = rng.normal(0, 0.15, (n, sh.shape[1] - 1, 3))
    ids = np.repeat(np.arange(len(surfaces)), counts).astype(np.int32)
    m = means.astype(np.float32)
    return GaussianScene(
        name=f"bench_room_{n}",
        means=m,
        quats=quats.astype(np.float32),
        log_scales=np.log(scales).astype(np.float32),
        opacities=rng.uniform(0.6, 0.99, n).astype(np.float32),
        sh=sh,
        object_ids=ids,
        objects=GaussianScene.summarise_objects(m, ids, [f"surface_{i}" for i in range(len(surfaces))]),
        bounds_min=np.array([0.0, 0.0, -h]),
        bounds_max=np.array([lx, ly, 0.0]),
    )


def random_poses(n: int, lo, hi, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Body poses in the middle 60% of the box [lo, hi]: positions [n, 3] m, xyzw quats [n, 4] (any yaw, small tilt)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    pos = lo + (0.2 + 0.6 * rng.random((n, 3))) * (hi - lo)
    quat = quat_from_euler(rng.normal(0, 0.1, n), rng.normal(0, 0.1, n), rng.uniform(-np.pi, np.pi, n))
    return pos, quat


def load_scene(spec: str | None, n_gaussians: int, sh_degree: int, seed: int) -> GaussianScene:
    """The random room, or a shipped scene built from conf/scene/<name>.yaml."""
    if spec is None:
        return room_scene(n_gaussians, sh_degree, seed)
    from flows.config import load_scene_spec
    from singer_core.scene import build_scene

    return build_scene(load_scene_spec(Path(spec).stem))  # conf/scene/<name>.yaml or <name>


def load_camera(path: Path) -> CameraParams:
    from omegaconf import OmegaConf

    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(CameraParams), OmegaConf.load(path)))


# --- timing ---------------------------------------------------------------------------------
def time_render(renderer, poses: torch.Tensor, batch: int, repeats: int, channels=None, channels_only: bool = False) -> float:
    """Median seconds per frame over `repeats` passes through `poses` in batches of `batch`."""
    cuda = poses.is_cuda

    def one_pass() -> float:
        if cuda:
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        for i in range(0, len(poses), batch):
            renderer.render(poses[i : i + batch], channels, channels_only=channels_only)
        if cuda:
            torch.cuda.synchronize()
        return (time.perf_counter() - t0) / len(poses)

    one_pass()
    return statistics.median(one_pass() for _ in range(repeats))


def run(
    scene_spec: str | None = None,
    gaussians: int = 20_000,
    sh_degree: int = 0,
    camera_path: Path = CONF / "camera" / "policy.yaml",
    render_path: Path = CONF / "render" / "torch.yaml",
    batches: tuple[int, ...] | list[int] = (1, 4, 16, 64),
    frames: int = 64,
    repeats: int = 3,
    threads: int | None = None,
    seed: int = 0,
    compositors: tuple[str, ...] | list[str] | None = None,
    channel_only: bool = False,
) -> dict:
    """Time every backend this machine has (torch-cpu; torch-cuda and gsplat with CUDA) on one scene and pose set.

    Shared by this script and `singer bench render`; prints one row per (backend, batch) as it goes and
    returns {"scene", "gaussians", "sh_degree", "camera", "threads", "sec_per_frame": {backend: {batch: s}}}.
    compositors: CPU compositors to time, each as its own backend row "torch-cpu-<name>" (default: only the
    render yaml's, as "torch-cpu"). channel_only: render a random [N, 1] channel alone (the semantic field's frames).
    torch's thread count is restored afterwards, so a caller's later work is not affected.
    """
    from omegaconf import OmegaConf

    prev_threads = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    try:
        camera = load_camera(camera_path)
        params = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(RenderParams), OmegaConf.load(render_path)))
        scene = load_scene(scene_spec, gaussians, sh_degree, seed)
        pos, quat = random_poses(frames, scene.bounds_min, scene.bounds_max, seed)
        poses = torch.as_tensor(camera.world_from_camera(pos, quat), dtype=torch.float32)
        gen = torch.Generator().manual_seed(seed)
        channels = torch.rand(scene.num_gaussians, 1, generator=gen) if channel_only else None
        print(
            f"scene {scene.name}: {scene.num_gaussians} Gaussians, SH degree {scene.sh_degree}; camera {camera.width}x"
            f"{camera.height} hfov {camera.hfov_deg} deg; torch {torch.__version__}, {torch.get_num_threads()} threads"
            + ("; one channel alone" if channel_only else "")
        )
        setups = [("torch-cpu", params, "cpu")]
        if compositors:
            setups = [(f"torch-cpu-{name}", replace(params, cpu_compositor=name), "cpu") for name in compositors]
        if torch.cuda.is_available():
            setups += [("torch-cuda", params, "cuda"), ("gsplat", replace(params, backend="gsplat", tile_size=16), "cuda")]
        results: dict[str, dict[int, float]] = {}
        print(f"{'backend':>15} {'batch':>6} {'ms/frame':>9} {'frames/s':>9}")
        for name, p, device in setups:
            renderer = make_renderer(scene, camera, p, device)
            for b in batches:
                ch = None if channels is None else channels.to(device)
                sec = time_render(renderer, poses.to(device), b, repeats, ch, channel_only)
                results.setdefault(name, {})[b] = sec
                print(f"{name:>15} {b:>6} {sec * 1e3:>9.2f} {1.0 / sec:>9.1f}")
        return {
            "scene": scene.name, "gaussians": scene.num_gaussians, "sh_degree": scene.sh_degree,
            "camera": [camera.width, camera.height, camera.hfov_deg], "threads": torch.get_num_threads(),
            "frames": frames, "repeats": repeats, "channel_only": channel_only, "sec_per_frame": results,
        }  # fmt: skip
    finally:
        torch.set_num_threads(prev_threads)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=None, help="conf/scene/<name>.yaml to build (default: random room)")
    ap.add_argument("--gaussians", type=int, default=20_000, help="size of the random room")
    ap.add_argument("--sh-degree", type=int, default=0)
    ap.add_argument("--camera", type=Path, default=CONF / "camera" / "policy.yaml")
    ap.add_argument("--render", type=Path, default=CONF / "render" / "torch.yaml")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 4, 16, 64])
    ap.add_argument("--frames", type=int, default=64, help="poses per timed pass")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's choice)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--compositor", nargs="+", choices=CPU_COMPOSITORS, help="CPU compositors to time (default: the yaml)")
    ap.add_argument("--channel-only", action="store_true", help="render one random channel alone (the semantic field's frames)")
    args = ap.parse_args(argv)
    res = run(args.scene, args.gaussians, args.sh_degree, args.camera, args.render, args.batches, args.frames,
              args.repeats, args.threads, args.seed, args.compositor, args.channel_only)["sec_per_frame"]  # fmt: skip
    if "gsplat" in res:
        for b in args.batches:
            print(f"batch {b}: torch-cuda / gsplat time ratio {res['torch-cuda'][b] / res['gsplat'][b]:.2f}")


if __name__ == "__main__":
    main()
