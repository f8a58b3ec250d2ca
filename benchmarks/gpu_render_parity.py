"""gsplat vs torch backend on CUDA: per-channel PSNR and frames/s at the policy resolution.

    python -m benchmarks.gpu_render_parity --out artifacts/bench/gpu_render_parity.json
    python -m benchmarks.gpu_render_parity --scenes conf/scene/office.yaml conf/scene/park.yaml --out parity.json

Scenes: random rooms (SH degree 0 and 3) plus any shipped scene configs named with --scenes (built with
singer_core.scene.build_scene). Both backends render a whole timed batch per internal call (max_batch raised
from the yaml's CPU value). `benchmarks.gpu_suite render` is the fuller version (100k Gaussians, the factory's
render path against raw gsplat, the shipped scenes' semantic field) that runs on a bare device machine.
For each: PSNR of gsplat against the torch backend for rgb, alpha,
depth (peak = the scene's max rendered depth) and two random splatted channels, then ms/frame and
frames/s of both backends at each batch size (median of --repeats passes). Writes all figures as JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
from dataclasses import replace
from pathlib import Path

import torch

from benchmarks.bench_render import CONF, load_camera, load_scene, random_poses, time_render
from singer_core.render import RenderParams, make_renderer


def psnr(a: torch.Tensor, b: torch.Tensor, peak: float) -> float:
    mse = torch.mean((a.double() - b.double()) ** 2).item()
    return math.inf if mse == 0 else 10.0 * math.log10(peak**2 / mse)


def parity(scene, camera, params: RenderParams, n_poses: int, batches: list[int], repeats: int, seed: int) -> dict:
    """PSNR and timings of the two CUDA backends on one scene."""
    pos, quat = random_poses(max(n_poses, *batches, 32), scene.bounds_min, scene.bounds_max, seed)
    poses = torch.as_tensor(camera.world_from_camera(pos, quat), dtype=torch.float32, device="cuda")
    gen = torch.Generator(device="cuda").manual_seed(seed)
    ch = torch.rand(scene.num_gaussians, 2, device="cuda", generator=gen)
    # max_batch: the yaml's 4 suits the CPU; on CUDA each backend takes a whole batch per internal call
    big = max(n_poses, *batches)
    renderers = {
        "torch": make_renderer(scene, camera, replace(params, backend="torch", max_batch=big), "cuda"),
        "gsplat": make_renderer(scene, camera, replace(params, backend="gsplat", tile_size=16, max_batch=big), "cuda"),
    }
    g = renderers["gsplat"].render(poses[:n_poses], ch)
    t = renderers["torch"].render(poses[:n_poses], ch)
    out = {
        "scene": scene.name,
        "gaussians": scene.num_gaussians,
        "sh_degree": scene.sh_degree,
        "psnr_db": {
            "rgb": psnr(g.rgb, t.rgb, 1.0),
            "alpha": psnr(g.alpha, t.alpha, 1.0),
            "depth": psnr(g.depth, t.depth, max(float(t.depth.max()), 1e-6)),
            "channels": psnr(g.channels, t.channels, 1.0),
        },
        "timing": {},
    }
    for name, r in renderers.items():
        for b in batches:
            sec = time_render(r, poses[: max(b, 32)], b, repeats, ch)
            out["timing"][f"{name}/batch{b}"] = {"ms_per_frame": sec * 1e3, "frames_per_s": 1.0 / sec}
    for b in batches:
        tt, tg = out["timing"][f"torch/batch{b}"], out["timing"][f"gsplat/batch{b}"]
        out["timing"][f"ratio_torch_over_gsplat/batch{b}"] = tt["ms_per_frame"] / tg["ms_per_frame"]
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="JSON file for the figures")
    ap.add_argument("--scenes", nargs="*", default=[], help="shipped scene configs (conf/scene/*.yaml)")
    ap.add_argument("--gaussians", type=int, default=20_000, help="size of the random rooms")
    ap.add_argument("--camera", type=Path, default=CONF / "camera" / "policy.yaml")
    ap.add_argument("--render", type=Path, default=CONF / "render" / "torch.yaml")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 16, 64, 256])
    ap.add_argument("--poses", type=int, default=32, help="poses compared for PSNR")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if not torch.cuda.is_available():
        raise SystemExit("gpu_render_parity needs a CUDA device")
    import gsplat
    from omegaconf import OmegaConf

    camera = load_camera(args.camera)
    params = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(RenderParams), OmegaConf.load(args.render)))
    scenes = [load_scene(None, args.gaussians, d, args.seed + d) for d in (0, 3)]
    scenes += [load_scene(s, 0, 0, args.seed) for s in args.scenes]
    report = {
        "device": torch.cuda.get_device_name(),
        "torch": torch.__version__,
        "gsplat": gsplat.__version__,
        "python": platform.python_version(),
        "camera": [camera.width, camera.height, camera.hfov_deg],
        "results": [],
    }
    for scene in scenes:
        res = parity(scene, camera, params, args.poses, args.batches, args.repeats, args.seed)
        report["results"].append(res)
        psnrs = " ".join(f"{k} {v:.1f}" for k, v in res["psnr_db"].items())
        print(f"{res['scene']} ({res['gaussians']} G, SH {res['sh_degree']}): PSNR dB {psnrs}")
        for b in args.batches:
            tt, tg = res["timing"][f"torch/batch{b}"], res["timing"][f"gsplat/batch{b}"]
            print(
                f"  batch {b:>4}: torch {tt['ms_per_frame']:8.3f} ms ({tt['frames_per_s']:8.0f} fps)  "
                f"gsplat {tg['ms_per_frame']:8.3f} ms ({tg['frames_per_s']:8.0f} fps)  "
                f"ratio {res['timing'][f'ratio_torch_over_gsplat/batch{b}']:.2f}"
            )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
