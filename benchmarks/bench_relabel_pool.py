"""DAgger flight stages with the relabelling in the stage's thread (under CasADi's lock) vs in worker processes
(`runner.mpc_processes`), three stages at a time as `runner.dagger_slots: 3` admits them; same labels checked.

    python benchmarks/bench_relabel_pool.py --artifacts DIR [--every 6] [--modes 0 1 2] [-- override ...]

DIR: a stage store holding a behaviour-cloned run of the config (`singer run experiment=standard`): its round-1
flight stages are recomputed in hard-linked copies of it, one copy per mode, and printed as wall and CPU seconds.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _cpu() -> float:
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--artifacts", type=Path, required=True)
    ap.add_argument("--every", type=int, default=6, help="every n-th training target's round-1 flight stage")
    ap.add_argument("--modes", type=int, nargs="+", default=[0, 1, 2], help="mpc_processes values")
    ap.add_argument("--work", type=Path, default=Path("/tmp/bench_relabel_pool"))
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args(argv)

    import torch

    from flows.config import load_config
    from flows.plan import make_plan
    from tasks.mpc_pool import shutdown
    from tasks.stage import StageContext, run_stage

    torch.set_num_threads(1)
    report = {"load_before": os.getloadavg()[0], "modes": {}}
    digests = {}
    for mode in ["warm-up", *args.modes]:  # the warm-up pays the process's first MPC build, kernels and sessions
        root = args.work / f"p{mode}"
        shutil.rmtree(root, ignore_errors=True)
        (root / "cache").mkdir(parents=True)
        for d in (args.artifacts / "cache").iterdir():
            if d.name != "dagger_fly":
                subprocess.run(["cp", "-al", str(d), str(root / "cache" / d.name)], check=True)
        cfg = load_config(["experiment=standard", f"paths.artifacts={root}", *args.overrides])
        plan = make_plan(cfg)
        nodes = plan.dagger[0].fly[::args.every] if mode != "warm-up" else plan.dagger[0].fly[1:2]
        ctx = StageContext(str(root), "cpu", 1, {"paths": {"artifacts": str(root)},
                                                 "tracking": {"uri": f"sqlite:///{root / 'mlflow.db'}"}},
                           0 if mode == "warm-up" else mode)
        t0, c0 = time.perf_counter(), _cpu()
        with ThreadPoolExecutor(3) as ex:
            recs = list(ex.map(run_stage, nodes, [ctx] * len(nodes)))
        shutdown()
        wall, cpu = time.perf_counter() - t0, _cpu() - c0
        if mode == "warm-up":
            shutil.rmtree(root, ignore_errors=True)
            continue
        labels = sum(r["summary"]["labels"] for r in recs)
        digests[mode] = [hashlib.sha256((ctx.store.path(n.name, n.key) / "rollouts.npz").read_bytes()).hexdigest()
                         for n in nodes]
        report["modes"][mode] = {"stages": len(nodes), "labels": labels, "wall_s": round(wall, 1),
                                 "cpu_s": round(cpu, 1), "labels_per_s": round(labels / wall, 1),
                                 "relabel_s": round(sum(r["summary"]["relabel_s"] for r in recs), 1),
                                 "fly_s": round(sum(r["summary"]["fly_s"] for r in recs), 1)}
        print(json.dumps({mode: report["modes"][mode]}), flush=True)
        shutil.rmtree(root, ignore_errors=True)
    base = args.modes[0]
    report["same_rollouts"] = all(digests[m] == digests[base] for m in args.modes)
    for m in args.modes[1:]:
        report[f"speedup_{m}_vs_{base}"] = round(report["modes"][base]["wall_s"] / report["modes"][m]["wall_s"], 2)
    report["load_after"] = os.getloadavg()[0]
    print(json.dumps(report, indent=1))
    return 0 if report["same_rollouts"] else 1


if __name__ == "__main__":
    sys.exit(main())
