"""`singer bench`: each suite measures our figure and the reference's on the same work, in the same run, and their ratio.

    singer bench                       # every suite, small sizes (a few minutes on 2 cores)
    singer bench --json policy mpc     # some suites, machine-readable
    singer bench --full planner        # the larger sizes of the per-module scripts

Every suite is a thin caller of the per-module benchmark (`python -m benchmarks.bench_X` runs the same code
with more options) and returns one dict:

    {suite, ours: {name, figure, unit}, reference: {name, figure, unit} | None, reason (when no reference),
     ratio (how many times faster ours is: reference time / ours, or ours rate / reference; None without a
     reference), ratio_meaning, machine, load (1-min load average before and after), wall_s, command, details}

Performance claims count only as ratios taken in one run on one machine, or as absolute figures with the
machine (and GPU) named, hence `machine` and `load` in every result.
"""

from __future__ import annotations

import contextlib
import os
import platform
import sys
import time
from collections.abc import Callable

import numpy as np
import torch

from singer_core.errors import SingerError

SUITES = ("render", "mpc", "planner", "perception", "policy", "factory", "semantics")


class BenchError(SingerError):
    """A benchmark cannot run as asked (an unknown suite name)."""


def machine_info() -> dict:
    """CPU model, cores, torch version and GPU name: what a figure needs beside it to mean anything."""
    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    gpu = torch.cuda.get_device_name() if torch.cuda.is_available() else None
    return {
        "cpu": cpu, "cores": os.cpu_count(), "cores_usable": len(os.sched_getaffinity(0)),
        "python": platform.python_version(), "torch": torch.__version__, "gpu": gpu,
    }  # fmt: skip


def _row(name: str, figure: float, unit: str) -> dict:
    return {"name": name, "figure": float(figure), "unit": unit}


def _ratio(ours: dict, ref: dict | None) -> float | None:
    """How many times faster ours is: rates (unit ending in /s) divide ours by the reference, times the reverse."""
    if ref is None:
        return None
    if ours["unit"].endswith("/s"):
        return ours["figure"] / ref["figure"]
    return ref["figure"] / ours["figure"]


def _result(suite: str, ours: dict, ref: dict | None, command: str, details: dict, reason: str | None = None,
            ratio_meaning: str | None = None) -> dict:
    return {
        "suite": suite, "ours": ours, "reference": ref, "reason": reason, "ratio": _ratio(ours, ref),
        "ratio_meaning": ratio_meaning or ("ours / reference" if ours["unit"].endswith("/s") else "reference / ours")
        + " (> 1: ours is faster)",
        "command": command, "details": details,
    }  # fmt: skip


def _cmd(suite: str, full: bool) -> str:
    return f"singer bench{' --full' if full else ''} {suite}"


# --- suites -------------------------------------------------------------------------------------
def bench_render(full: bool = False) -> dict:
    """torch splatting at the policy camera on the 20k-Gaussian room; gsplat on CUDA is the reference where present."""
    from benchmarks import bench_render as br

    batches = (1, 16, 64) if full else (16,)
    r = br.run(gaussians=20_000, batches=batches, frames=64 if full else 32, repeats=3 if full else 2, threads=1)
    sec, b = r["sec_per_frame"], batches[-1]
    details = {**r, "sec_per_frame": {k: {str(bb): s for bb, s in v.items()} for k, v in sec.items()}, "batch": b}
    what = f"{r['gaussians']} Gaussians, {r['camera'][0]}x{r['camera'][1]}, batch {b}"
    if "gsplat" in sec:
        ours = _row(f"torch backend, CUDA ({what})", 1e3 * sec["torch-cuda"][b], "ms/frame")
        ref = _row(f"gsplat backend, CUDA ({what})", 1e3 * sec["gsplat"][b], "ms/frame")
        details["torch_cpu_ms_per_frame"] = 1e3 * sec["torch-cpu"][b]
        return _result("render", ours, ref, _cmd("render", full), details)
    ours = _row(f"torch backend, CPU, 1 thread ({what})", 1e3 * sec["torch-cpu"][b], "ms/frame")
    reason = ("gsplat needs CUDA (none here); on a GPU machine: singer bench render, or "
              "python -m benchmarks.gpu_render_parity --out gpu_render_parity.json")
    return _result("render", ours, None, _cmd("render", full), details, reason)


def bench_mpc(full: bool = False) -> dict:
    """Our SQP+HPIPM expert vs CasADi+IPOPT replaying the same closed-loop problems on one core."""
    from benchmarks import bench_mpc as bm

    r = bm.run(codegen=full, branches=None if full else 1)
    label = "sqp_hpipm, compiled C" if full else "sqp_hpipm, CasADi VM"
    o, ref = r[label], r["ipopt (reference)"]
    what = f"N = {o['horizon_steps']}, {o['problems']} problems, one core"
    ours = _row(f"MPC {label} ({what})", o["median_ms"], "ms/solve (median)")
    refr = _row(f"CasADi + IPOPT ({what})", ref["median_ms"], "ms/solve (median)")
    return _result("mpc", ours, refr, _cmd("mpc", full), {"solvers": r})


def bench_planner(full: bool = False) -> dict:
    """Our RRT* (OMPL-style steering) vs OMPL RRTstar: same world, bounds, iterations; build time and path cost."""
    from benchmarks import bench_planner as bp

    r = bp.run(repeats=5 if full else 2)
    o, ompl = r["ours_plain"], r["ompl"]
    clean = {**r, **{k: {kk: v for kk, v in r[k].items() if kk != "root"} for k in ("ours", "ours_plain")}}  # root: ndarray
    what = f"{r['iterations']} iterations, 12 m room, median of {r['repeats']} seeds"
    ours = _row(f"singer RRT*, step_min=0 ({what}; best cost {o['cost']:.3f} m)", o["time"], "s/build")
    if isinstance(ompl, str):
        reason = f"{ompl} (pip install ompl, or pip install -e '.[dev]'; a wheel exists for CPython 3.11 on x86_64 Linux)"
        return _result("planner", ours, None, _cmd("planner", full), clean, reason)
    clean["cost_ratio_ours_over_ompl"] = o["cost"] / ompl["cost"]
    ref = _row(f"OMPL RRTstar, Python validity callback ({what}; best cost {ompl['cost']:.3f} m)", ompl["time"], "s/build")
    return _result("planner", ours, ref, _cmd("planner", full), clean)


def _states(scene, rollouts: int, steps: int, seed: int = 0) -> np.ndarray:
    """[R, T, 10] drone states (position, velocity 0, xyzw quat) at random poses in the room, for perceive_sequences."""
    from benchmarks.bench_render import random_poses

    pos, quat = random_poses(rollouts * steps, scene.bounds_min, scene.bounds_max, seed)
    return np.concatenate([pos, np.zeros_like(pos), quat], axis=1).reshape(rollouts, steps, 10)


def _images_per_s(fn: Callable[[], object], images: int, repeats: int) -> float:
    """Median images/s of `repeats` calls of fn (after one warm-up call)."""
    fn()
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        rates.append(images / (time.perf_counter() - t0))
    return float(np.median(rates))


def bench_perception(full: bool = False) -> dict:
    """The factory's perceive path (render + score + normalise/turbo) with the semantic field vs CLIPSeg.

    Same scene, states and policy camera for both; CLIPSeg renders RGB at its render_scale (640x360) and runs the
    small random-init towers of bench_clipseg on CPU (the full-size model needs a GPU: bench_clipseg).
    """
    import tempfile
    from pathlib import Path

    from omegaconf import OmegaConf

    from benchmarks import bench_clipseg as bc
    from benchmarks.bench_render import CONF, load_camera, room_scene
    from singer_core.perception import semantic_field as sf
    from singer_core.perception.clipseg import CLIPSegBackend
    from singer_core.perception.factory import perceive_sequences, render_camera
    from singer_core.render import RenderParams, make_renderer

    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        rollouts, steps, repeats = (4, 16, 3) if full else (2, 8, 2)
        n = rollouts * steps
        camera = load_camera(CONF / "camera" / "policy.yaml")
        rparams = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(RenderParams),
                                                      OmegaConf.load(CONF / "render" / "torch.yaml")))
        pparams = {name: OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(sf.PerceptionParams),
                                                              OmegaConf.load(CONF / "perception" / f"{name}.yaml")))
                   for name in ("semantic_field", "clipseg")}  # fmt: skip
        scene = room_scene(20_000)
        states = _states(scene, rollouts, steps)
        sim = torch.rand(scene.num_gaussians, generator=torch.Generator().manual_seed(0))
        field = sf.SemanticFieldBackend(pparams["semantic_field"])
        field_r = make_renderer(scene, camera, rparams, "cpu")
        sem = _images_per_s(lambda: perceive_sequences(field, field_r, camera, states, sim), n, repeats)

        cp = pparams["clipseg"]
        rgb_cam = render_camera(cp, camera)
        rgb_r = make_renderer(scene, rgb_cam, rparams, "cpu")
        model = bc.build(bc.SMALL, "cpu", "float32", "sdpa")
        emb = torch.randn(model.projection_dim, generator=torch.Generator().manual_seed(1))
        out_hw = (camera.height, camera.width)

        def clip_rate(engine) -> float:
            be = CLIPSegBackend(engine, emb, cp.normalizer_obj(), out_hw, cp.clipseg.score, cp.clipseg.batch_size)
            with torch.inference_mode():
                return _images_per_s(lambda: perceive_sequences(be, rgb_r, camera, states), n, repeats)

        clip_torch = clip_rate(model)
        details = {"images": n, "rollouts": rollouts, "steps": steps, "threads": 1, "gaussians": scene.num_gaussians,
                   "policy_hw": list(out_hw), "clipseg_render_hw": [rgb_cam.height, rgb_cam.width],
                   "clipseg_architecture": "small towers (bench_clipseg --cpu-small), random init, float32 on CPU",
                   "clipseg_torch_images_per_s": clip_torch}  # fmt: skip
        try:
            from singer_core.perception.clipseg_onnx import CLIPSegOnnx, export_onnx

            with tempfile.TemporaryDirectory() as tmp:
                path = export_onnx(model, Path(tmp) / "clipseg.onnx", "float32", opset=17)
                details["clipseg_onnxruntime_images_per_s"] = clip_rate(CLIPSegOnnx(path, "cpu", threads=1))
        except (ImportError, RuntimeError) as e:
            details["clipseg_onnxruntime_skipped"] = f"{type(e).__name__}: {e}"
    finally:
        torch.set_num_threads(prev)
    what = f"{scene.num_gaussians} Gaussians, {n} poses -> {out_hw[1]}x{out_hw[0]} heatmaps, CPU, 1 thread"
    ours = _row(f"semantic field: render similarity + normalise + turbo ({what})", sem, "images/s")
    ref = _row(f"CLIPSeg SMALL towers, torch fp32: RGB render {rgb_cam.width}x{rgb_cam.height} + 352x352 model ({what})",
               clip_torch, "images/s")
    return _result("perception", ours, ref, _cmd("perception", full), details)


def bench_policy(full: bool = False) -> dict:
    """SV-Net step at batch 1: onnxruntime (what flies) vs PyTorch on the same exported weights, one thread."""
    from benchmarks import bench_policy as bpol

    r = bpol.latency(threads=1, iters=500 if full else 200)
    what = f"SV-Net {r['w']}x{r['h']}, batch 1, 1 thread"
    ours = _row(f"onnxruntime ({what})", r["onnx_ms"], "ms/step (median)")
    ref = _row(f"PyTorch ({what})", r["torch_ms"], "ms/step (median)")
    return _result("policy", ours, ref, _cmd("policy", full), r)


def bench_factory(full: bool = False) -> dict:
    """Generate end to end: samples/s through the Prefect flow vs the same stages in process without Prefect (runner=inline).

    Small: the smoke preset, no informational thread-pool run. Full: the quick preset, as
    `python -m benchmarks.bench_factory --only overhead`. Both after a smoke warm-up (imports, text encoder).
    """
    from benchmarks import bench_factory as bf

    preset = "quick" if full else "smoke"
    r = bf.run(preset, only="overhead", warmup=True, thread_pool=full)
    o = r["overhead"]
    n = o["plain"]["samples"]
    ours = _row(f"Prefect flow, one stage at a time ({preset} preset, {n} samples, {o['flow_serial']['tasks']} tasks)",
                n / o["flow_serial"]["wall_s"], "samples/s")
    ref = _row(f"plain loop, runner=inline ({preset} preset, same stages)", o["plain"]["samples_per_s"], "samples/s")
    g, c = o["plain"]["generation"], o["plain"]["cache"]
    notes = [f"generation {g['samples_per_s']:.1f} samples/s ({', '.join(g['stages'])} stages, plain loop; target >= 150)",
             f"cache {c['cache_bytes_per_sample'] / 1e3:.1f} KB/sample vs dataset {c['dataset_bytes_per_sample'] / 1e3:.1f} "
             f"KB/sample = {c['cache_over_dataset']:.2f}x (target <= 2x)"]
    return _result("factory", ours, ref, _cmd("factory", full), r,
                   ratio_meaning="flow samples/s over plain-loop samples/s (1 - ratio: what orchestration costs)") | {
        "notes": notes}


def bench_semantics(full: bool = False) -> dict:
    """Paraphrase benchmark (tests/data/paraphrases.yaml): share of paraphrases located on the right object by the
    ranking rule vs the rule before it (one absolute cosine threshold), MiniLM; CLIP too where its weights exist.
    Full adds the sweep of where each number works on the tune half."""
    from benchmarks import bench_semantics as bs

    r = bs.run(("minilm", "clip"), iou=True, do_sweep=full)
    m = r["encoders"].get("minilm")
    if m is None:
        raise BenchError(f"semantics benchmark: the MiniLM encoder did not load ({r['skipped'].get('minilm')})")
    o, ref = m["ours"]["all"], m["reference"]["all"]
    what = (f"{o['pairs']} pairs, {o['must_fail']} must-fail; wrong {100 * o['wrong']:.1f}%, "
            f"must-fail failing {100 * o['must_fail_failing']:.0f}%")
    ours = _row(f"ranking rule, MiniLM ({what}; held-out half {100 * m['ours']['held_out']['right']:.1f}%)",
                100 * o["right"], "% located right")
    what = f"wrong {100 * ref['wrong']:.1f}%, must-fail failing {100 * ref['must_fail_failing']:.0f}%"
    refr = _row(f"one absolute threshold 0.55 (the rule before issue 16), MiniLM ({what})", 100 * ref["right"], "% located right")
    res = _result("semantics", ours, refr, _cmd("semantics", full), r,
                  ratio_meaning="ours / reference located-right share (> 1: ours finds more)")
    res["ratio"] = o["right"] / max(ref["right"], 1e-9)
    return res


RUNNERS: dict[str, Callable[[bool], dict]] = {
    "render": bench_render, "mpc": bench_mpc, "planner": bench_planner, "perception": bench_perception,
    "policy": bench_policy, "factory": bench_factory, "semantics": bench_semantics,
}  # fmt: skip


def check_suites(names: list[str] | None) -> list[str]:
    """The suites to run, in the canonical order; an unknown name is a BenchError naming the valid ones."""
    names = list(names or SUITES)
    bad = [n for n in names if n not in RUNNERS]
    if bad:
        raise BenchError(f"unknown benchmark suite '{bad[0]}': choose from {', '.join(SUITES)}")
    return [s for s in SUITES if s in names]


def run_suites(names: list[str] | None = None, full: bool = False, on_result: Callable[[dict], None] | None = None) -> list[dict]:
    """Run the named suites (all by default) one after another; each result gets machine, load and wall time.

    The per-module scripts print progress to stdout; here it goes to stderr so that `--json` output stays clean.
    """
    suites, machine, results = check_suites(names), machine_info(), []
    for name in suites:
        load0, t0 = os.getloadavg()[0], time.perf_counter()
        with contextlib.redirect_stdout(sys.stderr):
            res = RUNNERS[name](full)
        res.update(machine=machine, load=[round(load0, 2), round(os.getloadavg()[0], 2)], wall_s=time.perf_counter() - t0)
        results.append(res)
        if on_result:
            on_result(res)
    return results


def format_result(r: dict) -> str:
    """Three lines per suite: ours, the reference (or why there is none), the ratio with the load it was taken under."""

    def fig(row: dict) -> str:
        return f"{row['figure']:.4g} {row['unit']}  {row['name']}"

    lines = [f"== {r['suite']}  ({r['wall_s']:.0f} s, load {r['load'][0]} -> {r['load'][1]} on {r['machine']['cores']} cores)",
             f"  ours       {fig(r['ours'])}"]
    if r["reference"] is None:
        lines.append(f"  reference  skipped: {r['reason']}")
    else:
        lines += [f"  reference  {fig(r['reference'])}", f"  ratio      {r['ratio']:.3g}  ({r['ratio_meaning']})"]
    lines += [f"  also       {note}" for note in r.get("notes", [])]  # a suite's further figures (factory: cache size)
    return "\n".join(lines)
