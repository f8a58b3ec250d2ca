"""Whole-factory figures: Prefect's orchestration overhead vs the same stages in a plain loop (with the plain loop's
generation rate and cache size), rollouts on 2 local Dask workers vs 1, and generation's peak memory.

    python -m benchmarks.bench_factory                          # overhead and dask, quick preset
    python -m benchmarks.bench_factory --only overhead --preset smoke
    python -m benchmarks.bench_factory --only dask --json out.json
    python -m benchmarks.bench_factory --only memory            # peak RSS of generate, 12 vs 24 branches

overhead: the generate DAG of the preset run in process without Prefect (runner=inline) and by the generate flow,
each from an empty artifacts root in this process, after a smoke-preset warm-up (imports, text encoder, kernels).
The flow runs on a one-thread task runner so both do the same work one stage at a time: the difference is what
Prefect costs (task and flow runs, state updates to the API, cache-key checks, result persistence). On a shared
machine the stages' own compute varies more than that, so the orchestration time is also measured directly: the
flow's wall time minus the time its tasks ran (Prefect's records), against the plain loop's wall time. Both report
to a Prefect server started beforehand (as with `singer ui`), so its start-up is reported, not counted. The flow's
default thread pool (stages overlapping) is timed too, for information.

generation (printed with the plain loop): samples over the seconds of the rollouts, shard (render + perceive +
write) and dataset stages; cache: the bytes under cache/ (every stage, the dataset included) over the dataset's.

memory: `singer generate` (runner=inline) in a fresh process per size, at planner.branches.num_branches 12 and 24;
the peak RSS is the line the command prints last.

dask: only the rollout tasks of the preset (upstream stages copied from the plain run), submitted by a flow through
`runner=dask runner.address=...` to a LocalCluster of 1, then 2, worker processes (1 thread each) that is started
and warmed up (imports) before the clock starts. The rollout outputs must be bit-identical across worker counts.

Load from other processes changes every figure on a small machine: the load average is recorded with each one.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

UPSTREAM = ("scene", "centroid", "tree", "trajectories")


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_prefect_server(home: Path) -> tuple[subprocess.Popen, float]:
    """A Prefect server on a free loopback port for this process's flows; returns it and its start-up seconds."""
    port = _free_port()
    env = {**os.environ, "PREFECT_HOME": str(home), "PREFECT_UI_ENABLED": "false"}
    env.pop("PREFECT_API_URL", None)
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "prefect", "server", "start", "--host", "127.0.0.1", "--port",
                             str(port)], env=env, stdout=open(home / "server.log", "w"), stderr=subprocess.STDOUT,
                            start_new_session=True)
    url = f"http://127.0.0.1:{port}/api"
    while True:
        try:
            with urllib.request.urlopen(url + "/health", timeout=2) as r:  # noqa: S310 - loopback
                if r.status == 200:
                    break
        except OSError:
            if proc.poll() is not None or time.perf_counter() - t0 > 300:
                raise RuntimeError(f"the Prefect server did not start; see {home / 'server.log'}") from None
            time.sleep(0.5)
    os.environ["PREFECT_API_URL"] = url
    return proc, time.perf_counter() - t0


GENERATION = ("rollouts", "shard", "dataset")  # the expert-sample work: fly, render + perceive + write, assemble


def plain(overrides: list[str]) -> dict:
    """The generate flow's body in this process without Prefect (runner=inline), with the seconds each stage took,
    the generation rate (samples over the seconds of GENERATION's stages) and the cache's size (`cache_sizes`)."""
    from flows.pipeline import generate_flow
    from tasks.store import StageStore

    load0, t0, c0 = _load(), time.perf_counter(), time.process_time()
    out = generate_flow.fn(overrides=overrides, inline=True)
    out["wall_s"], out["cpu_s"], out["load"] = time.perf_counter() - t0, time.process_time() - c0, [load0, _load()]
    store = StageStore(Path(out["dataset_path"]).parents[3])
    timings: dict[str, float] = {}
    for stage_dir in store.root.iterdir():
        for marker in stage_dir.glob("*/stage.json"):
            timings[stage_dir.name] = timings.get(stage_dir.name, 0.0) + json.loads(marker.read_text()).get("elapsed_s", 0.0)
    out["timings_s"] = timings
    n, gen_s = out["dataset"]["samples"], sum(timings.get(st, 0.0) for st in GENERATION)
    out["generation"] = {"samples": n, "seconds": gen_s, "samples_per_s": n / gen_s if gen_s else 0.0,
                         "stages": list(GENERATION)}
    out["cache"] = cache_sizes(store.root, Path(out["dataset_path"]), n)
    return out


def cache_sizes(cache: Path, dataset: Path, samples: int) -> dict:
    """The stage cache's bytes (per stage and in all) against the dataset's, per sample: the issue's target is a whole
    cache of at most 2x the dataset's bytes per sample (the shards hold the perceived frames once, compressed).

    Each inode counts once (`tasks.store.disk_bytes`): the datasets' image and semantic files are hard links to the
    shards'. A stage's figure is what its outputs hold, so files shared by stages count in each of them, and the
    per-stage figures add up to more than the cache's; `shared_bytes` says by how much."""
    from tasks.store import disk_bytes

    per_stage = {d.name: disk_bytes([d]) for d in sorted(cache.iterdir()) if d.is_dir()}
    total, ds = disk_bytes([cache]), disk_bytes([dataset])
    return {"stage_bytes": per_stage, "cache_bytes": total, "dataset_bytes": ds, "samples": samples,
            "shared_bytes": sum(per_stage.values()) - total,
            "cache_bytes_per_sample": total / max(samples, 1), "dataset_bytes_per_sample": ds / max(samples, 1),
            "cache_over_dataset": total / ds if ds else float("inf")}


def print_generation(p: dict) -> None:
    g, c = p["generation"], p["cache"]
    print(f"generation ({', '.join(g['stages'])}): {g['samples']} samples in {g['seconds']:.1f} s = "
          f"{g['samples_per_s']:.1f} samples/s (target >= 150 on 2 cores)  (load {p['load']})")
    print(f"cache: {c['cache_bytes_per_sample'] / 1e3:.1f} KB/sample in all vs the dataset's "
          f"{c['dataset_bytes_per_sample'] / 1e3:.1f} KB/sample = {c['cache_over_dataset']:.2f}x (target <= 2x); "
          + ", ".join(f"{k} {v / 1e6:.1f} MB" for k, v in c["stage_bytes"].items())
          + f" (files hard-linked between stages count in each: {c.get('shared_bytes', 0) / 1e6:.1f} MB)")


def flow(overrides: list[str], serial: bool) -> dict:
    from prefect.task_runners import ThreadPoolTaskRunner

    from flows.pipeline import generate_flow

    fl = generate_flow.with_options(task_runner=ThreadPoolTaskRunner(max_workers=1)) if serial else generate_flow
    load0, t0 = _load(), time.perf_counter()
    state = fl(overrides=overrides, return_state=True)
    out = state.result()
    out["wall_s"], out["load"] = time.perf_counter() - t0, [load0, _load()]
    out["task_s"] = task_seconds(state.state_details.flow_run_id)
    out["outside_tasks_s"] = out["wall_s"] - sum(out["task_s"].values())
    return out


def task_seconds(flow_run_id) -> dict[str, float]:
    """Seconds spent running each stage's tasks (Prefect's own run-time records), by task name."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterId

    with get_client(sync_client=True) as client:
        runs = client.read_task_runs(flow_run_filter=FlowRunFilter(id=FlowRunFilterId(any_=[flow_run_id])))
    out: dict[str, float] = {}
    for r in runs:
        name = r.name.rsplit("-", 1)[0]
        out[name] = out.get(name, 0.0) + r.total_run_time.total_seconds()
    return out


def bench_overhead(base: list[str], tmp: Path, report: dict, warmup: bool = True, thread_pool: bool = True) -> Path:
    """Plain loop vs Prefect flow; returns the plain run's artifacts root (the dask benchmark reuses its upstream).

    warmup=False skips the smoke warm-up (a caller that already warmed up, or `singer bench factory`'s short
    default, whose plain run then pays the first imports); thread_pool=False skips the informational thread-pool run.
    """
    from singer_core.data.verify import content_digest

    if warmup:
        t0 = time.perf_counter()
        warm = ["experiment=smoke", f"paths.artifacts={tmp / 'warmup'}"]
        plain(warm)
        flow(warm, serial=True)  # every stage cached: warms the Prefect client, and the fresh server's first-use work
        print(f"warm-up (smoke: plain loop, then the flow on its cache): {time.perf_counter() - t0:.1f} s")
    p = plain(base + [f"paths.artifacts={tmp / 'plain'}"])
    n = p["dataset"]["samples"]
    print(f"plain loop: {n} samples in {p['wall_s']:.1f} s = {n / p['wall_s']:.1f} samples/s  (load {p['load']})")
    for st, sec in sorted(p["timings_s"].items(), key=lambda kv: -kv[1]):
        print(f"  {st:<13} {sec:7.2f} s  ({100 * sec / p['wall_s']:4.1f}%)")
    print_generation(p)
    f1 = flow(base + [f"paths.artifacts={tmp / 'flow-serial'}"], serial=True)
    over = f1["wall_s"] / p["wall_s"] - 1
    same = content_digest(f1["dataset_path"]) == content_digest(p["dataset_path"])
    tasks = sum(d["computed"] + d["cached"] for d in f1["stages"].values())
    print(f"Prefect flow, one stage at a time: {f1['wall_s']:.1f} s for {tasks} tasks; overhead vs plain loop "
          f"{100 * over:+.1f}% ({f1['wall_s'] - p['wall_s']:+.1f} s, {1e3 * (f1['wall_s'] - p['wall_s']) / tasks:+.0f} "
          f"ms/task); same dataset: {same}  (load {f1['load']}); outside tasks {f1['outside_tasks_s']:.1f} s")
    for st, sec in sorted(f1["task_s"].items(), key=lambda kv: -kv[1]):
        print(f"  {st:<24} {sec:7.2f} s inside tasks")
    orch = f1["outside_tasks_s"] / p["wall_s"]
    print(f"orchestration (flow wall - time inside its tasks): {f1['outside_tasks_s']:.1f} s = {100 * orch:.1f}% of the "
          f"plain loop (target <= 10%)")
    f2 = flow(base + [f"paths.artifacts={tmp / 'flow-threads'}"], serial=False) if thread_pool else None
    if f2 is not None:
        print(f"Prefect flow, default thread pool: {f2['wall_s']:.1f} s ({f2['wall_s'] / p['wall_s']:.2f}x the plain loop)"
              f"  (load {f2['load']})")
    report["overhead"] = {
        "plain": {"wall_s": p["wall_s"], "samples": n, "samples_per_s": n / p["wall_s"], "stage_s": p["timings_s"],
                  "load": p["load"], "generation": p["generation"], "cache": p["cache"]},
        "flow_serial": {"wall_s": f1["wall_s"], "tasks": tasks, "task_s": f1["task_s"],
                        "outside_tasks_s": f1["outside_tasks_s"], "load": f1["load"]},
        "flow_threads": {"wall_s": f2["wall_s"], "load": f2["load"]} if f2 is not None else None,
        "overhead_vs_plain": over, "overhead_ms_per_task": 1e3 * (f1["wall_s"] - p["wall_s"]) / tasks,
        "orchestration_vs_plain": orch,
        "same_dataset": same,
    }
    if not same:
        raise SystemExit("the flow's dataset differs from the plain loop's")
    return tmp / "plain"


def peak_rss(overrides: list[str]) -> dict:
    """`singer generate` (runner=inline) in a fresh process: the peak RSS it prints last (MiB), wall seconds, samples."""
    import re

    load0, t0 = _load(), time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "flows.cli", "generate", "runner=inline", *overrides],
                         capture_output=True, text=True, check=False)
    if res.returncode:
        raise SystemExit(f"singer generate {' '.join(overrides)} failed: {res.stderr.strip().splitlines()[-1:]}")
    m = re.search(r"peak RSS: ([\d,]+) MiB this process", res.stdout)
    samples = re.search(r"dataset: (\d+) samples", res.stdout)
    return {"peak_rss_mib": int(m.group(1).replace(",", "")), "wall_s": time.perf_counter() - t0,
            "samples": int(samples.group(1)), "load": [load0, _load()]}


def bench_memory(base: list[str], tmp: Path, report: dict, branches: tuple[int, int] = (12, 24)) -> None:
    """Peak RSS of generation with planner.branches.num_branches at a and 2a: the rollout batches stream into their
    shards one at a time, so the peak should stay flat as branches (and samples) double."""
    runs = {b: peak_rss([*base, f"planner.branches.num_branches={b}", f"paths.artifacts={tmp / f'mem{b}'}"])
            for b in branches}
    for b, r in runs.items():
        print(f"generate with {b} branches: {r['samples']} samples, peak RSS {r['peak_rss_mib']} MiB, "
              f"{r['wall_s']:.0f} s  (load {r['load']})")
    a, b = branches
    growth = runs[b]["peak_rss_mib"] / runs[a]["peak_rss_mib"]
    print(f"peak RSS {b} vs {a} branches: {growth:.2f}x for {runs[b]['samples'] / max(runs[a]['samples'], 1):.2f}x the "
          "samples (target: flat)")
    report["memory"] = {"runs": runs, "rss_ratio": growth}


def build_upstream(overrides: list[str]) -> Path:
    """Only the stages before the rollouts (scene, centroid, tree, trajectories), in a plain loop."""
    from flows.config import load_config
    from flows.plan import make_plan
    from tasks.stage import StageContext, run_stage

    cfg = load_config(overrides)
    ctx = StageContext(str(cfg.paths.artifacts))
    for tp in make_plan(cfg).targets:
        for n in (tp.scene, tp.centroid, tp.tree, tp.trajectories):
            run_stage(n, ctx)
    return Path(cfg.paths.artifacts)


def _warm() -> int:
    """Run on every worker before timing: the imports a rollout task needs."""
    import tasks.prefect_tasks  # noqa: F401  (singer_core, CasADi, torch, Prefect)

    return os.getpid()


def rollouts_only(overrides: list[str]) -> list[str]:
    """A flow submitting only the rollout tasks of the plan (its upstream must be in the store); returns their keys."""
    from prefect import flow as prefect_flow

    from flows.config import load_config
    from flows.plan import make_plan
    from flows.progress import StageProgress
    from flows.runner import execute
    from tasks.stage import StageContext

    @prefect_flow(name="bench rollouts")
    def run(overrides: list[str]) -> list[str]:
        cfg = load_config(overrides)
        nodes = [n for tp in make_plan(cfg).targets for n in tp.rollouts]
        execute(cfg, StageContext(str(cfg.paths.artifacts)), nodes, StageProgress(enabled=False))
        return [n.key for n in nodes]

    return run(overrides)


def _digest(folder: Path) -> str:
    return hashlib.sha256((folder / "rollouts.npz").read_bytes()).hexdigest()


def bench_dask(base: list[str], tmp: Path, upstream: Path, report: dict, repeats: int = 1) -> None:
    """repeats > 1 alternates the order (1, 2, then 2, 1, ...) and reports the median of each worker count."""
    import statistics

    import dask
    from distributed import Client, LocalCluster

    from flows.config import load_config
    from tasks.store import flatten

    settings = flatten(load_config(base + ["runner=dask"]).runner.dask)  # the Dask settings runner=dask uses
    runs: dict[int, list[dict]] = {1: [], 2: []}
    digests: dict[int, list[str]] = {}
    for rep in range(repeats):
        for w in ((1, 2) if rep % 2 == 0 else (2, 1)):
            art = tmp / f"dask{w}-{rep}"
            for st in UPSTREAM:
                shutil.copytree(upstream / "cache" / st, art / "cache" / st)
            with dask.config.set(settings), \
                    LocalCluster(n_workers=w, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
                    Client(cluster) as client:
                pids = client.run(_warm)
                load0, t0 = _load(), time.perf_counter()
                keys = rollouts_only(base + [f"paths.artifacts={art}", "runner=dask",
                                             f"runner.address={cluster.scheduler_address}"])
                runs[w].append({"wall_s": time.perf_counter() - t0, "load": [load0, _load()], "tasks": len(keys)})
            found = [_digest(art / "cache" / "rollouts" / k) for k in keys]
            if digests.setdefault(w, found) != found:
                raise SystemExit(f"rollouts differ between repetitions on {w} workers")
            print(f"rollouts on {w} Dask worker process(es) {sorted(pids.values())}: {len(keys)} tasks in "
                  f"{runs[w][-1]['wall_s']:.1f} s  (load {runs[w][-1]['load']})")
            shutil.rmtree(art)
    plain = [_digest(upstream / "cache" / "rollouts" / k) for k in keys] if (upstream / "cache" / "rollouts").is_dir() else None
    same = digests[1] == digests[2] and (plain is None or plain == digests[1])
    median = {w: statistics.median(r["wall_s"] for r in rs) for w, rs in runs.items()}
    speedup = median[1] / median[2]
    print(f"2 workers vs 1: {speedup:.2f}x (median of {repeats}; target >= 1.7x); rollouts identical across workers and the "
          f"plain loop: {same}")
    report["dask"] = {"workers": runs, "median_wall_s": median, "speedup_2_over_1": speedup, "identical_rollouts": same}
    if not same:
        raise SystemExit("rollouts differ between worker counts")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--only", choices=("overhead", "dask", "memory"),
                    help="one benchmark (memory: peak RSS at 12 vs 24 branches, never run by default: it generates twice)")
    ap.add_argument("--json", type=Path, help="write the figures here")
    ap.add_argument("--repeat", type=int, default=1, help="dask: repetitions per worker count (median reported)")
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args(argv)
    report = run(args.preset, args.only, args.overrides, repeats=args.repeat)
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))


def run(preset: str = "quick", only: str | None = None, overrides: list[str] | None = None, warmup: bool = True,
        thread_pool: bool = True, repeats: int = 1) -> dict:
    """Both benchmarks (or `only` one) in a fresh temporary artifacts root and Prefect server; returns the report.

    Shared by this script and `singer bench factory`; warmup and thread_pool are passed to bench_overhead.
    """
    overrides = list(overrides or [])
    base = [f"experiment={preset}", *overrides]
    tmp = Path(tempfile.mkdtemp(prefix="singer-bench-"))
    os.environ.pop("PREFECT_API_URL", None)
    from flows.env import configure

    configure(tmp / "env")
    server, startup = start_prefect_server(tmp / "env" / "prefect")
    report: dict = {"machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.processor() or platform.system()}",
                    "preset": preset, "overrides": overrides, "prefect_server_startup_s": startup,
                    "load_at_start": _load()}
    print(f"Prefect server up in {startup:.1f} s (not counted); load {report['load_at_start']}")
    try:
        upstream = None
        if only == "memory":
            bench_memory(base, tmp, report)
        if only in (None, "overhead"):
            upstream = bench_overhead(base, tmp, report, warmup, thread_pool)
        if only in (None, "dask"):
            if upstream is None:
                upstream = build_upstream(base + [f"paths.artifacts={tmp / 'upstream'}"])
            bench_dask(base, tmp, upstream, report, repeats)
    finally:
        server.terminate()
        server.wait(30)
        os.environ.pop("PREFECT_API_URL", None)  # the server is gone: a caller's later flows must not report to it
    shutil.rmtree(tmp, ignore_errors=True)  # kept on failure, for the server log
    return report


if __name__ == "__main__":
    main()
