"""The GPU measurements of issue 18 in one script per section, each writing one JSON file (for one device call).

    python -m benchmarks.gpu_suite render   --out $OUT/render.json     # parity (PSNR) + frames/s, 100k Gaussians
    python -m benchmarks.gpu_suite perceive --out $OUT/perceive.json   # CLIPSeg perceive stage end to end
    python -m benchmarks.gpu_suite train    --out $OUT/train.json      # SV-Net training samples/s, batch 256
    python -m benchmarks.gpu_suite render --device cpu --small --out /tmp/r.json   # CPU dry run (torch backend only)

`benchmarks/device/run_suite.sh` runs all of them (and `bench_clipseg`) on the device machine; CLIPSeg's model
throughput rows are `benchmarks/bench_clipseg.py`'s. Needs only singer_core, torch, numpy, omegaconf (camera and
render yaml), gsplat (CUDA rows), transformers (perceive) and zarr (train): no Prefect, Hydra, MLflow or CasADi.
The shipped scenes come prebuilt from `python -m benchmarks.gpu_prep` (their semantic field needs the packaged
text encoder, which is too big to carry).

render: for each scene (random rooms of SH degree 0 and 3, and the prebuilt shipped scenes) PSNR of gsplat
    against the torch backend per channel: rgb, alpha, depth (peak: the torch depth's max), semantic (the query
    score channel, peak 1) and rgb_sh (no channels: gsplat evaluates the SH itself). Then frames/s at each batch
    size on a random room of --gaussians (100k) at the policy camera, for
      torch        TorchSplatRenderer on CUDA (max_batch = the batch), poses on the device
      gsplat_raw   one gsplat.rasterization call per batch on prepared inputs (colours rgb + semantic, viewmats,
                   Ks): the reference
      factory      the factory's render path: make_renderer(conf/render/gsplat.yaml).render(poses from the host,
                   similarity [N, 1]), as perceive_sequences calls it
      gsplat_raw_unpacked  the same raw call with packed=False (a lead for the backend's choice)
    and the whole semantic-field perceive stage (`perceive_sequences`: render + copy to host + normaliser +
    turbo) on 40-step rollouts, with either backend.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
import traceback
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from benchmarks.bench_render import CONF, load_camera, random_poses, room_scene
from singer_core.geometry import quat_from_euler
from singer_core.render import CameraParams, RenderParams, make_renderer
from singer_core.scene.gaussian_scene import GaussianScene

ROOT = Path(__file__).resolve().parents[1]
PREP = ROOT / ".device" / "scenes"


# --- helpers ----------------------------------------------------------------------------------------
def load_params(path: Path) -> RenderParams:
    from omegaconf import OmegaConf

    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(RenderParams), OmegaConf.load(path)))


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def median_time(fn, device: torch.device, repeats: int, warmup: int = 1) -> tuple[float, list[float]]:
    """Median wall seconds of fn() over `repeats` runs after `warmup` runs (device synchronised around each)."""
    for _ in range(warmup):
        fn()
    sync(device)
    times = []
    for _ in range(repeats):
        sync(device)
        t0 = time.perf_counter()
        fn()
        sync(device)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def psnr(a: torch.Tensor, b: torch.Tensor, peak: float) -> float:
    mse = torch.mean((a.double() - b.double()) ** 2).item()
    return math.inf if mse == 0 else 10.0 * math.log10(peak**2 / mse)


def machine() -> dict:
    info = {"python": platform.python_version(), "torch": torch.__version__, "cuda": torch.version.cuda,
            "numpy": np.__version__, "host_cpus": os.cpu_count()}
    if torch.cuda.is_available():
        p = torch.cuda.get_device_properties(0)
        info.update(device=torch.cuda.get_device_name(0), sms=p.multi_processor_count,
                    memory_gib=round(p.total_memory / 2**30, 1))
    else:
        info["device"] = platform.processor() or "cpu"
    try:
        import gsplat

        info["gsplat"] = gsplat.__version__
    except ImportError:
        info["gsplat"] = None
    return info


def have_gsplat(device: torch.device) -> bool:
    if device.type != "cuda":
        return False
    try:
        import gsplat  # noqa: F401
    except ImportError:
        return False
    return True


def shipped_scenes(names: list[str]) -> list[tuple[GaussianScene, np.ndarray]]:
    """The prebuilt scenes of benchmarks.gpu_prep with their query score, checked against its manifest."""
    manifest = json.loads((PREP / "manifest.json").read_text())
    out = []
    for name in names:
        scene = GaussianScene.load(PREP / f"{name}.npz")
        if scene.digest() != manifest[name]["digest"]:
            raise SystemExit(f"{name}: prebuilt scene digest differs from the manifest; rerun benchmarks.gpu_prep")
        out.append((scene, np.load(PREP / f"{name}_scores.npy")))
    return out


def room_with_field(n: int, sh_degree: int, seed: int) -> tuple[GaussianScene, np.ndarray]:
    """A random room and a semantic-field-like channel: one score in [0, 1] per object (surface), one object hot."""
    scene = room_scene(n, sh_degree, seed)
    rng = np.random.default_rng(seed + 100)
    per_object = rng.uniform(0.0, 0.4, len(scene.objects)).astype(np.float32)
    per_object[rng.integers(len(per_object))] = 1.0
    return scene, per_object[scene.object_ids]


def rollout_states(scene: GaussianScene, rollouts: int, steps: int, seed: int) -> np.ndarray:
    """[R, T, 10] states (position, velocity, xyzw quaternion): 1 m/s straight flights with a slow yaw, inside the
    middle of the scene's bounds (as random_poses)."""
    pos0, _ = random_poses(rollouts, scene.bounds_min, scene.bounds_max, seed)
    rng = np.random.default_rng(seed)
    yaw0 = rng.uniform(-np.pi, np.pi, rollouts)
    t = np.arange(steps) * 0.05
    yaw = yaw0[:, None] + 0.3 * t[None]
    vel = np.stack([np.cos(yaw0), np.sin(yaw0), np.zeros(rollouts)], 1)
    x = np.zeros((rollouts, steps, 10))
    x[..., :3] = pos0[:, None] + 0.5 * t[None, :, None] * vel[:, None]
    x[..., 3:6] = 0.5 * vel[:, None]
    x[..., 6:10] = quat_from_euler(np.zeros(yaw.size), np.zeros(yaw.size), yaw.reshape(-1)).reshape(rollouts, steps, 4)
    return x


def write(out: Path, report: dict) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=1, default=float))
    print(f"wrote {out}", flush=True)


# --- render ---------------------------------------------------------------------------------------------
def parity(scene: GaussianScene, score: np.ndarray, camera: CameraParams, torch_p: RenderParams, gsplat_p: RenderParams,
           device: torch.device, n_poses: int, seed: int) -> dict:
    pos, quat = random_poses(n_poses, scene.bounds_min, scene.bounds_max, seed)
    poses = torch.as_tensor(camera.world_from_camera(pos, quat), dtype=torch.float32, device=device)
    sem = torch.as_tensor(score, device=device)[:, None]
    t_r = make_renderer(scene, camera, replace(torch_p, max_batch=n_poses), device)
    g_r = make_renderer(scene, camera, gsplat_p, device)
    t, g = t_r.render(poses, sem), g_r.render(poses, sem)
    t0, g0 = t_r.render(poses), g_r.render(poses)
    res = {"scene": scene.name, "gaussians": scene.num_gaussians, "sh_degree": scene.sh_degree, "poses": n_poses,
           "psnr_db": {"rgb": psnr(g.rgb, t.rgb, 1.0), "alpha": psnr(g.alpha, t.alpha, 1.0),
                       "depth": psnr(g.depth, t.depth, max(float(t.depth.max()), 1e-6)),
                       "semantic": psnr(g.channels, t.channels, 1.0), "rgb_sh": psnr(g0.rgb, t0.rgb, 1.0)},
           "max_abs": {"rgb": float((g.rgb - t.rgb).abs().max()), "semantic": float((g.channels - t.channels).abs().max()),
                       "depth_m": float((g.depth - t.depth).abs().max())},
           "mean_alpha": float(t.alpha.mean()), "depth_max_m": float(t.depth.max())}
    print(f"{scene.name} ({scene.num_gaussians} G, SH {scene.sh_degree}): PSNR dB "
          + " ".join(f"{k} {v:.1f}" for k, v in res["psnr_db"].items()), flush=True)
    return res


def throughput(scene: GaussianScene, score: np.ndarray, camera: CameraParams, torch_p: RenderParams,
               gsplat_p: RenderParams | None, device: torch.device, batches: list[int], repeats: int, seed: int,
               pool: int = 1024) -> dict:
    """frames/s per (variant, batch) on one scene (each batch size renders `pool` poses a pass, batch 1 256 of them);
    see the module docstring for the variants."""
    pool = max(pool, 4 * max(batches))
    pos, quat = random_poses(pool, scene.bounds_min, scene.bounds_max, seed)
    poses_host = torch.as_tensor(camera.world_from_camera(pos, quat), dtype=torch.float32)
    poses = poses_host.to(device)
    sem = torch.as_tensor(score, device=device)[:, None]
    variants = {}
    for b in batches:
        variants[("torch", b)] = (make_renderer(scene, camera, replace(torch_p, max_batch=b), device), poses)
    if gsplat_p is not None:
        factory = make_renderer(scene, camera, gsplat_p, device)
        for b in batches:
            variants[("factory", b)] = (factory, poses_host)
    out: dict = {"scene": scene.name, "gaussians": scene.num_gaussians, "sh_degree": scene.sh_degree,
                 "camera": [camera.width, camera.height], "pool": pool, "repeats": repeats, "fps": {}, "ms_per_call": {}}

    def frames_for(b: int) -> int:
        return min(256, pool) if b == 1 else pool

    for (name, b), (renderer, src) in variants.items():
        n = frames_for(b)

        def run(renderer=renderer, src=src, n=n, b=b):
            for i in range(0, n, b):
                renderer.render(src[i: i + b], sem)

        sec, _ = median_time(run, device, repeats)
        out["fps"].setdefault(name, {})[str(b)] = n / sec
        out["ms_per_call"].setdefault(name, {})[str(b)] = 1e3 * sec / math.ceil(n / b)
        print(f"  {name:>22} batch {b:>4}: {n / sec:>10,.0f} frames/s", flush=True)
    if gsplat_p is not None:
        import gsplat

        from singer_core.render.gsplat_backend import rigid_inverse
        from singer_core.render.sh_eval import sh_to_rgb

        r = factory
        colors = torch.cat([sh_to_rgb(0, r.sh, r.means), sem], 1).contiguous() if r.sh_degree == 0 else None
        for packed in (True, False):
            name = "gsplat_raw" if packed else "gsplat_raw_unpacked"
            for b in batches:
                n = frames_for(b)
                views = [rigid_inverse(poses[i: i + b]).contiguous() for i in range(0, n, b)]
                ks = r.K.expand(b, 3, 3).contiguous()
                bg = torch.zeros(b, colors.shape[1], device=device)

                def run(views=views, ks=ks, bg=bg, packed=packed):
                    for v in views:
                        gsplat.rasterization(r.means, r.quats_wxyz, r.scales, r.opacities, colors, v, ks[: len(v)],
                                             camera.width, camera.height, near_plane=r.near, far_plane=float(camera.far),
                                             radius_clip=0.0, eps2d=gsplat_p.eps2d, sh_degree=None, packed=packed,
                                             tile_size=gsplat_p.tile_size, backgrounds=bg[: len(v)], render_mode="RGB+ED",
                                             rasterize_mode="classic")

                sec, _ = median_time(run, device, repeats)
                out["fps"].setdefault(name, {})[str(b)] = n / sec
                out["ms_per_call"].setdefault(name, {})[str(b)] = 1e3 * sec / len(views)
                print(f"  {name:>22} batch {b:>4}: {n / sec:>10,.0f} frames/s", flush=True)
        out["factory_over_raw"] = {str(b): out["fps"]["factory"][str(b)] / out["fps"]["gsplat_raw"][str(b)] for b in batches}
    out["torch_over_raw"] = ({str(b): out["fps"]["torch"][str(b)] / out["fps"]["gsplat_raw"][str(b)] for b in batches}
                             if gsplat_p is not None else None)
    if device.type == "cuda":
        out["peak_memory_gib"] = round(torch.cuda.max_memory_allocated(device) / 2**30, 2)
    return out


def perceive_rate(scene: GaussianScene, score: np.ndarray, camera: CameraParams, params: RenderParams,
                  device: torch.device, rollouts: int, steps: int, repeats: int, seed: int) -> dict:
    """The semantic-field perceive stage (perceive_sequences) end to end: frames/s including host work."""
    from singer_core.perception.factory import make_backend, perceive_sequences
    from singer_core.perception.semantic_field import PerceptionParams

    p = PerceptionParams("semantic_field", "max", 1e-6, 12.0)
    backend = make_backend(p, "query", (camera.height, camera.width), str(device))
    renderer = make_renderer(scene, camera, params, device)
    sim = torch.as_tensor(score, dtype=torch.float32, device=device)
    states = rollout_states(scene, rollouts, steps, seed)
    sec, times = median_time(lambda: perceive_sequences(backend, renderer, camera, states, sim), device, repeats)
    t0 = time.perf_counter()
    images, semantic = perceive_sequences(backend, renderer, camera, states[: max(1, 256 // steps)], sim)
    one_call = time.perf_counter() - t0
    frames = rollouts * steps
    return {"backend": params.backend, "max_batch": params.max_batch, "rollouts": rollouts, "steps": steps,
            "frames": frames, "frames_per_s": frames / sec, "times_s": times, "one_group_s": one_call,
            "mean_image": float(images.mean()), "semantic_max": float(semantic.max())}


def render_section(args) -> dict:
    device = torch.device(args.device)
    camera = load_camera(CONF / "camera" / "policy.yaml")
    torch_p = load_params(CONF / "render" / "torch.yaml")
    gsplat_p = load_params(CONF / "render" / "gsplat.yaml") if have_gsplat(device) else None
    report: dict = {"section": "render", "machine": machine(), "camera": [camera.width, camera.height, camera.hfov_deg],
                    "command": " ".join(sys.argv), "parity": [], "errors": []}
    n_room = 2000 if args.small else args.parity_gaussians
    scenes = [room_with_field(n_room, d, args.seed + d) for d in (0, 3)]
    if not args.small and PREP.joinpath("manifest.json").is_file():
        scenes += shipped_scenes(args.scenes)
    elif not args.small:
        report["errors"].append(f"no prebuilt scenes under {PREP}: run python -m benchmarks.gpu_prep first")
    if gsplat_p is not None:
        for scene, score in scenes:
            try:
                report["parity"].append(parity(scene, score, camera, torch_p, gsplat_p, device, args.poses, args.seed))
            except Exception as e:  # keep going: the timings matter as much
                traceback.print_exc()
                report["errors"].append(f"parity {scene.name}: {type(e).__name__}: {e}")
    else:
        report["errors"].append("gsplat not available on this device: parity and gsplat rows skipped")
    write(args.out, report)
    batches = [1, 4] if args.small else args.batches
    big, big_score = room_with_field(500 if args.small else args.gaussians, 0, args.seed)
    print(f"throughput: {big.name}, {big.num_gaussians} Gaussians, {camera.width}x{camera.height}", flush=True)
    report["throughput"] = throughput(big, big_score, camera, torch_p, gsplat_p, device, batches, args.repeats, args.seed,
                                      16 if args.small else args.pool)
    write(args.out, report)
    if gsplat_p is not None and not args.small:  # the factory path on the real scenes at the factory's batch
        report["throughput_shipped"] = []
        for scene, score in scenes[2:]:
            print(f"throughput: {scene.name}", flush=True)
            report["throughput_shipped"].append(throughput(scene, score, camera, torch_p, gsplat_p, device,
                                                           [max(batches)], args.repeats, args.seed, args.pool))
        write(args.out, report)
    report["perceive_semantic_field"] = []
    steps = 4 if args.small else 40
    rollouts = 2 if args.small else args.rollouts
    for params in ([gsplat_p] if gsplat_p is not None else []) + [replace(torch_p, max_batch=256)]:
        try:
            r = perceive_rate(big, big_score, camera, params, device, rollouts, steps, args.repeats, args.seed)
            print(f"perceive (semantic field, {params.backend}): {r['frames_per_s']:,.0f} frames/s", flush=True)
            report["perceive_semantic_field"].append(r)
        except Exception as e:
            traceback.print_exc()
            report["errors"].append(f"perceive {params.backend}: {type(e).__name__}: {e}")
    write(args.out, report)
    return report


# --- CLIPSeg perceive stage -----------------------------------------------------------------------------
PREPROCESSOR = {"do_normalize": True, "do_resize": True, "do_rescale": True, "rescale_factor": 1 / 255,
                "image_mean": [0.485, 0.456, 0.406], "image_std": [0.229, 0.224, 0.225], "resample": 2,
                "size": {"height": 352, "width": 352}, "image_processor_type": "ViTImageProcessor",
                "processor_class": "CLIPSegProcessor"}  # CIDAS/clipseg-rd64-refined's preprocessor_config.json


def write_checkpoint(root: Path, small: bool) -> Path:
    """A randomly initialised rd64-refined CLIPSeg in Hugging Face layout (save_pretrained), with a tiny byte-level
    BPE tokenizer in CLIP's file layout (the text tower runs once per query, so its vocabulary does not matter)."""
    from transformers import CLIPSegConfig, CLIPSegForImageSegmentation, CLIPTokenizer

    from benchmarks.bench_clipseg import RD64_REFINED, SMALL

    root.mkdir(parents=True, exist_ok=True)
    letters = "abcdefghijklmnopqrstuvwxyz"
    vocab = [*letters, *(c + "</w>" for c in letters), "ch", "re", "<|startoftext|>", "<|endoftext|>"]
    (root / "vocab.json").write_text(json.dumps({t: i for i, t in enumerate(vocab)}))
    (root / "merges.txt").write_text("#version: 0.2\nc h\nr e\n")
    CLIPTokenizer(str(root / "vocab.json"), str(root / "merges.txt")).save_pretrained(root)
    arch = json.loads(json.dumps(SMALL if small else RD64_REFINED))
    n = len(vocab)
    arch["text_config"].update(vocab_size=n, bos_token_id=n - 2, eos_token_id=n - 1, pad_token_id=n - 1,
                               max_position_embeddings=16)
    torch.manual_seed(0)
    CLIPSegForImageSegmentation(CLIPSegConfig(**arch)).eval().save_pretrained(root)
    (root / "preprocessor_config.json").write_text(json.dumps(PREPROCESSOR, indent=2))
    return root


def perceive_section(args) -> dict:
    """perceive_sequences with perception=clipseg (conf/perception/clipseg.yaml, engine torch) on the office scene:
    RGB at 640x360 through the render yaml's backend, CLIPSeg fp16, sigmoid, normaliser and turbo; frames/s."""
    import tempfile

    import yaml

    from singer_core.perception.clipseg import CLIPSegParams
    from singer_core.perception.factory import make_backend, perceive_sequences, render_camera
    from singer_core.perception.semantic_field import PerceptionParams

    device = torch.device(args.device)
    camera = load_camera(CONF / "camera" / "policy.yaml")
    params = load_params(CONF / "render" / ("gsplat.yaml" if have_gsplat(device) else "torch.yaml"))
    if params.backend == "torch":
        params = replace(params, max_batch=16 if device.type == "cuda" else 4)
    cfg = yaml.safe_load((CONF / "perception" / "clipseg.yaml").read_text())
    report: dict = {"section": "perceive", "machine": machine(), "command": " ".join(sys.argv), "render": params.backend}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        weights = write_checkpoint(Path(tmp) / "clipseg-rd64-refined", args.small)
        report["checkpoint_write_s"] = time.perf_counter() - t0
        clip = CLIPSegParams(**{**cfg["clipseg"], "weights": str(weights)})
        perception = PerceptionParams(cfg["backend"], cfg["normalizer"], cfg["eps"], cfg["rate_hz"], clip)
        if args.small:
            scene, _ = room_with_field(2000, 0, args.seed)
        else:
            scene, _ = shipped_scenes(["office"])[0]
        rcam = render_camera(perception, camera)
        renderer = make_renderer(scene, rcam, params, device)
        t0 = time.perf_counter()
        backend = make_backend(perception, "office chair", (camera.height, camera.width), str(device))
        report["load_s"] = time.perf_counter() - t0
        steps = 4 if args.small else 40
        rollouts = 2 if args.small else args.rollouts
        states = rollout_states(scene, rollouts, steps, args.seed)
        sec, times = median_time(lambda: perceive_sequences(backend, renderer, camera, states, None), device, args.repeats)
        frames = rollouts * steps
        # the two parts, on one group of the factory's size (256 // steps rollouts)
        flat = states[: max(1, 256 // steps)].reshape(-1, 10)
        poses = torch.as_tensor(camera.world_from_camera(flat[:, :3], flat[:, 6:10]), dtype=torch.float32)
        frames_out = renderer.render(poses)
        render_s, _ = median_time(lambda: renderer.render(poses), device, args.repeats)
        score_s, _ = median_time(lambda: backend.score(frames_out), device, args.repeats)
        report.update({
            "scene": scene.name, "gaussians": scene.num_gaussians, "render_camera": [rcam.width, rcam.height],
            "policy_hw": [camera.height, camera.width], "clipseg_batch": clip.batch_size, "score": clip.score,
            "dtype": str(backend.engine.dtype), "rollouts": rollouts, "steps": steps, "frames": frames,
            "frames_per_s": frames / sec, "times_s": times,
            "group_frames": len(poses), "group_render_fps": len(poses) / render_s, "group_score_fps": len(poses) / score_s,
        })  # fmt: skip
    print(f"perceive (clipseg, {params.backend} render at {rcam.width}x{rcam.height}): {report['frames_per_s']:,.0f} "
          f"frames/s; render alone {report['group_render_fps']:,.0f}/s, CLIPSeg score alone {report['group_score_fps']:,.0f}/s",
          flush=True)
    write(args.out, report)
    return report


# --- SV-Net training --------------------------------------------------------------------------------------
def train_section(args) -> dict:
    """samples/s of both SV-Net stages at --train-batch on a synthetic dataset (bench_policy's), data loading included.

    Each --train-variant is a set of TrainParams overrides ("num_workers=4", "data_on_device=true"); keys the
    committed TrainParams lacks are dropped (train.py is being reworked: the variants adapt to its fields).
    """
    import dataclasses
    import subprocess
    import tempfile

    from benchmarks.bench_policy import synthetic_dataset
    from singer_core.policy import TrainParams, train

    device = torch.device(args.device)
    fields = {f.name for f in dataclasses.fields(TrainParams)}
    report: dict = {"section": "train", "machine": machine(), "command": " ".join(sys.argv), "runs": [],
                    "train_params_fields": sorted(fields)}
    try:
        report["train_py_git"] = subprocess.run(["git", "log", "-1", "--format=%h %s", "--", "singer_core/policy/train.py"],
                                                capture_output=True, text=True, cwd=ROOT).stdout.strip()
    except OSError:
        pass
    variants, seen = [], set()
    for text in args.train_variant:
        kv = {}
        for item in filter(None, text.split(",")):
            k, v = item.split("=")
            if k in fields:
                kv[k] = json.loads(v)
        key = json.dumps(kv, sort_keys=True)
        if key not in seen:
            seen.add(key)
            variants.append(kv)
    rollouts = 4 if args.small else args.train_rollouts
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        ds = synthetic_dataset(Path(tmp), rollouts, 72, 128)
        report["dataset_write_s"] = time.perf_counter() - t0
        report["dataset_rollouts"] = rollouts
        for i, kv in enumerate(variants):
            params = TrainParams(epochs_history=args.train_epochs, epochs_command=args.train_epochs,
                                 batch_size=args.train_batch, val_fraction=0.2,
                                 max_batches_per_epoch=2 if args.small else None, **kv)
            t0 = time.perf_counter()
            try:
                res = train(ds, params, Path(tmp) / f"train{i}", str(device))
            except Exception as e:
                traceback.print_exc()
                report["runs"].append({"overrides": kv, "error": f"{type(e).__name__}: {e}"})
                continue
            wall = time.perf_counter() - t0
            last = {h["stage"]: h.get("samples_per_s") for h in res.history}
            report["runs"].append({
                "overrides": kv, "batch_size": args.train_batch, "epochs": args.train_epochs,
                "train_samples": res.num_train_samples, "samples_per_s": res.samples_per_s,
                "last_epoch_samples_per_s": last, "wall_s": wall,
                "history": [{k: h[k] for k in ("stage", "epoch", "train_loss", "samples_per_s") if k in h} for h in res.history],
            })  # fmt: skip
            print(f"train (batch {args.train_batch}, {kv or 'defaults'}): " + ", ".join(
                f"{k} {v:,.0f} samples/s (last epoch {last.get(k) or 0:,.0f})" for k, v in res.samples_per_s.items()),
                flush=True)
            write(args.out, report)
    write(args.out, report)
    return report


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("section", choices=["render", "perceive", "train"])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--small", action="store_true", help="tiny sizes: a CPU dry run of the code paths")
    ap.add_argument("--scenes", nargs="+", default=["office", "donut_kitchen"], help="prebuilt shipped scenes")
    ap.add_argument("--gaussians", type=int, default=100_000, help="random room for the frames/s rows")
    ap.add_argument("--parity-gaussians", type=int, default=20_000, help="random rooms for the PSNR rows")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 16, 64, 256])
    ap.add_argument("--poses", type=int, default=32, help="poses compared for PSNR")
    ap.add_argument("--pool", type=int, default=1024, help="poses rendered per timed pass (batch 1: 256)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--rollouts", type=int, default=64, help="40-step rollouts in the perceive rows")
    ap.add_argument("--train-rollouts", type=int, default=128, help="synthetic dataset size (80 samples each)")
    ap.add_argument("--train-batch", type=int, default=256)
    ap.add_argument("--train-epochs", type=int, default=3)
    ap.add_argument("--train-variant", nargs="+", default=["", "num_workers=4", "data_on_device=true"],
                    help="TrainParams overrides per training run (k=v[,k=v]; JSON values); unknown keys are dropped")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    {"render": render_section, "perceive": perceive_section, "train": train_section}[args.section](args)


if __name__ == "__main__":
    main()
