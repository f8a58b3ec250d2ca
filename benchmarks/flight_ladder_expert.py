"""The ladder's top rung, measured: the privileged tree expert flown on the evaluation splits' own trials.

    python benchmarks/flight_ladder_expert.py [--trials 20] [--artifacts DIR] [--out DIR] [-- override ...]

Composes the config (default preset: quick) with the overrides, builds each split target's scene and
locates its query as the evaluation does (`prepare_task`), and takes the target's RRT* tree from a stage
cache (`--artifacts`: a `singer generate paths.artifacts=DIR` run; easy targets are the training queries,
so their trees are the ones the data came from) or, for a target without one (medium, hard), grows it
with the same planner config. Then `evaluate` flies the expert (conf/expert/mpc.yaml + tree_expert.yaml,
privileged θ) on exactly the starts and θ the policy and the baseline fly, and prints per split the
outcome rates (Wilson 95 %), time inside the goal region and final speed, plus the same per trial.
Writes metrics.json, report.md, outcome bars and top-down trajectory plots under --out.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[1]


def training_tree(artifacts: Path | None, centroid: np.ndarray):
    """The cached tree grown from this centroid (a training query's), or None."""
    from singer_core.planning import Tree

    if artifacts is None:
        return None
    for f in sorted((artifacts / "cache" / "tree").glob("*/tree.npz")):
        tree = Tree.load(f)
        if np.allclose(tree.centroid, centroid, atol=1e-9, rtol=0):
            return tree
    return None


def prepare_targets(cfg, wanted: list[str], artifacts: Path | None, splits=None) -> tuple[dict, dict, dict, dict]:
    """(scenes by name, tasks by split, trees by (scene, query), tree sources by "scene|query") for the wanted
    splits (of `splits`, default cfg.eval.splits): scenes built from conf/scene, queries located as the
    evaluation does, trees from the stage cache when one was grown from the same centroid (training
    queries), else grown here with cfg.planner."""
    from flows.config import load_scene_spec
    from singer_core.evaluation import prepare_task, split_seed
    from singer_core.planning import RRTStar
    from singer_core.scene import build_scene
    from singer_core.semantics import make_encoder

    encoder = make_encoder(cfg.semantics, "cpu")
    scenes, tasks, trees, sources = {}, {}, {}, {}
    for split in cfg.eval.splits if splits is None else splits:
        if split.name not in wanted:
            continue
        tasks[split.name] = []
        for t in split.targets:
            if t.scene not in scenes:
                scenes[t.scene] = build_scene(load_scene_spec(t.scene))
            task = prepare_task(scenes[t.scene], t.query, encoder, cfg.semantics)
            tasks[split.name].append(task)
            if (t.scene, t.query) in trees:
                continue
            tree = training_tree(artifacts, task.target)
            sources[f"{t.scene}|{t.query}"] = "training (stage cache)" if tree is not None else "grown here"
            if tree is None:
                sc = scenes[t.scene]
                rng = np.random.default_rng(np.random.SeedSequence(cfg.seed, spawn_key=(split_seed(f"{t.scene}|{t.query}"),)))
                tree = RRTStar(cfg.planner).build(sc.opaque_points(cfg.sim.collision_min_opacity), sc.bounds_min,
                                                  sc.bounds_max, task.target, rng)
            trees[(t.scene, t.query)] = tree
    return scenes, tasks, trees, sources


def tree_expert_params(overrides: list[str] | None = None):
    """conf/expert/tree_expert.yaml (plus key=value overrides) as TreeExpertParams (not in the composed
    config's schema yet)."""
    from singer_core.control import TreeExpertParams

    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TreeExpertParams),
                                               OmegaConf.load(ROOT / "conf" / "expert" / "tree_expert.yaml"),
                                               OmegaConf.from_dotlist(list(overrides or []))))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=20, help="trials per split (eval.trials_per_split)")
    ap.add_argument("--splits", default="", help="comma-separated split names (default: all of eval.splits)")
    ap.add_argument("--artifacts", type=Path, default=None, help="stage cache with the training trees")
    ap.add_argument("--out", type=Path, default=Path("/tmp/flight_ladder_expert"))
    ap.add_argument("--tree-expert", action="append", default=[], metavar="KEY=VALUE",
                    help="override a conf/expert/tree_expert.yaml key, e.g. --tree-expert replan_period_s=0.05")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. experiment=quick eval.duration_s=15")
    args = ap.parse_args(argv)

    from flows.config import load_config
    from singer_core.control import MPCExpert, TreeExpert
    from singer_core.evaluation import ExpertController, FlightSetup, evaluate, summarize
    from singer_core.evaluation.report import markdown_table, write_report

    torch.set_num_threads(1)
    load0 = os.getloadavg()
    cfg = load_config(args.overrides)
    tree_params = tree_expert_params(args.tree_expert)
    params = dataclasses.replace(cfg.eval, trials_per_split=args.trials, video_trials=0)
    wanted = [s for s in args.splits.split(",") if s] or [s.name for s in params.splits]
    setup = FlightSetup(cfg.drone, cfg.camera, cfg.render, cfg.sim, cfg.perception, cfg.randomization, cfg.device)
    expert = TreeExpert(tree_params, MPCExpert(cfg.expert, cfg.drone), cfg.trajectory)
    t0 = time.perf_counter()
    scenes, tasks, trees, sources = prepare_targets(cfg, wanted, args.artifacts)
    print(f"prepared {sum(map(len, tasks.values()))} targets in {time.perf_counter() - t0:.1f} s; trees: "
          + ", ".join(f"{k} ({v}, {trees[tuple(k.split('|'))].num_nodes} nodes)" for k, v in sources.items()), flush=True)

    ctrl = ExpertController(expert, trees, cfg.sim.collision_min_opacity)
    trials, timings = [], {}
    for name, ts in tasks.items():
        t1 = time.perf_counter()
        trials += evaluate({"expert": ctrl}, {name: ts}, setup, params,
                           progress=lambda msg: print("  " + msg, flush=True))
        timings[name] = time.perf_counter() - t1
    load1 = os.getloadavg()

    print(f"\n{'split':7} {'scene':12} {'query':15} {'#':>3} {'outcome':11} {'end':9} {'t_goal':>6} {'in_goal':>7} "
          f"{'v_end':>6} {'d_end':>6} {'d_min':>6}")
    for t in trials:
        print(f"{t.split:7} {t.scene:12} {t.query[:15]:15} {t.trial:3d} {t.outcome:11} {t.end_reason:9} "
              f"{'-' if t.time_to_goal is None else f'{t.time_to_goal:.1f}':>6} {t.time_in_goal:7.2f} {t.final_speed:6.2f} "
              f"{t.final_distance:6.2f} {t.min_distance:6.2f}")
    summary = summarize(trials)
    print("\n" + markdown_table(summary))
    for name, secs in timings.items():
        print(f"{name}: {params.trials_per_split} trials flown in {secs:.0f} s")
    print(f"load average (1, 5, 15 min) before {tuple(round(v, 2) for v in load0)}, after {tuple(round(v, 2) for v in load1)}; "
          f"{os.cpu_count()} CPUs")
    extra = {"trees": sources, "timings_s": timings, "loadavg_before": load0, "loadavg_after": load1,
             "overrides": args.overrides, "tree_expert": dataclasses.asdict(tree_params)}
    files = write_report(trials, args.out, scenes, fps=cfg.drone.control_hz, goal_radius=cfg.sim.goal_radius, extra=extra)
    print(json.dumps({k: v for k, v in files.items() if k != "trajectories"}), f"+ {len(files['trajectories'])} plots")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
