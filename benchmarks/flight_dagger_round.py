"""One DAgger round by hand, measured: fly β·expert + (1 − β)·policy in the training scenes, label with the expert,
aggregate with the expert data, retrain, evaluate.

    python benchmarks/flight_dagger_round.py --dataset DIR/dataset.zarr --checkpoint command.pt --artifacts DIR
        [--beta 0] [--starts 24] [--trials 20] [--out DIR] [-- override ...]

Until the DAgger stages exist (issue 14 §2) this runs a round on singer_core alone: starts drawn with the
evaluation's protocol (`sample_starts`: hovering 3-6 m from the object, facing it) in the *training*
targets (queries.targets) from a seed stream of their own ("dagger"), so never the evaluation's starts;
`MixedController` flies them, `dagger_batch` labels every visited state with the tree expert and cuts
2 s windows; they are rendered and perceived as the perceive stage does (`perceive_sequences`), written
as one extra part next to the expert data's shards (same Zarr schema, the flights' trial numbers offset
into their own branch ids), aggregated, and SV-Net is trained from scratch on the aggregate with conf/train.
The new policy then flies the evaluation splits (its own starts and θ, 20 per split). β = 1 adds expert
flights from evaluation-like starts instead (the data lacks drones at rest 3-6 m from the object).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.flight_ladder_expert import prepare_targets, tree_expert_params  # noqa: E402

BRANCH_OFFSET = 1_000_000  # DAgger flights' branch ids, clear of the expert rollouts'


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", type=Path, required=True, help="the expert dataset (Zarr) the policy was trained on")
    ap.add_argument("--checkpoint", type=Path, required=True, help="its command-stage checkpoint (flown at β < 1)")
    ap.add_argument("--artifacts", type=Path, required=True, help="the stage cache: training trees and shards")
    ap.add_argument("--beta", type=float, default=0.0)
    ap.add_argument("--starts", type=int, default=24, help="DAgger flights per training target")
    ap.add_argument("--trials", type=int, default=20, help="evaluation trials per split afterwards")
    ap.add_argument("--out", type=Path, default=Path("/tmp/flight_dagger_round"))
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args(argv)

    from flows.config import load_config
    from singer_core.control import ExpertMap, MPCExpert, TreeExpert
    from singer_core.data import ShardWriter, SingerDataset, finalize_dataset
    from singer_core.evaluation import (
        EvalSplit,
        EvalTarget,
        ExpertController,
        FlightSetup,
        MixedController,
        PolicyController,
        dagger_batch,
        evaluate,
        fly_trials,
        sample_starts,
        split_seed,
        summarize,
    )
    from singer_core.evaluation.report import markdown_table, write_report
    from singer_core.perception.factory import make_backend, perceive_sequences, render_camera
    from singer_core.policy import PolicyRuntime, export_onnx, load_checkpoint, onnx_session, train
    from singer_core.render import make_renderer
    from tasks.planning import stable_id

    torch.set_num_threads(1)
    load0 = os.getloadavg()
    cfg = load_config(args.overrides)
    out = args.out
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    setup = FlightSetup(cfg.drone, cfg.camera, cfg.render, cfg.sim, cfg.perception, cfg.randomization, cfg.device)
    expert = TreeExpert(tree_expert_params(), MPCExpert(cfg.expert, cfg.drone), cfg.trajectory)
    train_split = EvalSplit("dagger", [EvalTarget(t.scene, t.query) for t in cfg.queries.targets])
    scenes, tasks, trees, _ = prepare_targets(cfg, ["dagger"], args.artifacts, [train_split])
    experts = ExpertController(expert, trees, cfg.sim.collision_min_opacity)
    runtime = PolicyRuntime(onnx_session(export_onnx(load_checkpoint(args.checkpoint)[0], out / "round0.onnx")), cfg.runtime)
    mixed = MixedController(runtime, experts, args.beta, seed=cfg.seed)
    params = dataclasses.replace(cfg.eval, video_trials=0)
    window = cfg.dataset.window_steps or int(round(cfg.dataset.window_s * cfg.dataset.control_hz))

    # --- fly the mixture in the training targets, label, perceive, write one part ---------------------------
    staging = out / "staging"
    base = SingerDataset.open(args.dataset)
    parts = sorted(p for p in (args.artifacts / "cache" / "shard").glob("*/staging/part-000000"))
    parts = [p for p in parts if (p / "zarr.json").exists()]
    staging.mkdir()
    for i, p in enumerate(parts):
        (staging / f"part-{i:06d}").symlink_to(p.resolve(), target_is_directory=True)
    writer = ShardWriter(staging, cfg.dataset, cfg.drone.u_min.tolist(), cfg.drone.u_max.tolist())
    stats, t0 = [], time.perf_counter()
    flown = []
    for j, task in enumerate(tasks["dagger"]):
        rng = np.random.default_rng(np.random.SeedSequence(cfg.seed, spawn_key=(split_seed("dagger"), j)))
        x0, theta = sample_starts(task, setup, params, rng, args.starts)
        trials = []
        for a in range(0, args.starts, params.batch_size):
            c = slice(a, min(args.starts, a + params.batch_size))
            trials += fly_trials(mixed, task, setup, params, x0[c], theta[c], name=f"dagger(beta={args.beta})",
                                 first_trial=a)
        flown += trials
        emap = ExpertMap.build(trees[(task.scene.name, task.query)], task.scene.opaque_points(cfg.sim.collision_min_opacity))
        batch = dagger_batch(expert, emap, trials, window)
        stats.append({"query": task.query, **batch.stats})
        renderer = make_renderer(task.scene, render_camera(cfg.perception, cfg.camera), cfg.render, cfg.device)
        backend = make_backend(cfg.perception, task.query, (cfg.camera.height, cfg.camera.width), cfg.device)
        sim = torch.as_tensor(np.asarray(task.similarity, np.float32), device=cfg.device)
        images, semantic = perceive_sequences(backend, renderer, cfg.camera, batch.states.astype(np.float64), sim)
        r, t = batch.states.shape[:2]
        sid, qid = stable_id("scene", task.scene.name), stable_id("query", task.query)
        arrays = {
            "image": images.reshape(r * t, *images.shape[2:]), "semantic": semantic.reshape(r * t, *semantic.shape[2:]),
            "state": batch.states.reshape(r * t, -1), "action": batch.actions.reshape(r * t, -1),
            "theta": np.repeat(batch.theta, t, axis=0), "t": np.tile(batch.t, r),
            "scene_id": np.full(r * t, sid, np.int32), "query_id": np.full(r * t, qid, np.int32),
            "tree_id": np.full(r * t, stable_id("tree", task.scene.name, task.query), np.int32),
            "branch_id": np.repeat(batch.branch_ids + BRANCH_OFFSET, t).astype(np.int32),
            "rollout_id": np.repeat(batch.rollout_ids + BRANCH_OFFSET, t).astype(np.int32),
        }
        writer.write(len(parts) + j, arrays, scenes={sid: task.scene.name}, queries={qid: task.query})
    fly_s = time.perf_counter() - t0
    outcomes = {o: sum(t.outcome == o for t in flown) for o in {t.outcome for t in flown}}
    print(f"round flights (beta={args.beta}): {len(flown)} flights, outcomes {outcomes}; labelled {stats}; {fly_s:.0f} s",
          flush=True)
    agg = finalize_dataset(staging, out / "dataset.zarr", cfg.dataset, config={"dagger_beta": args.beta})
    ds = SingerDataset.open(agg)
    print(f"aggregate: {base.num_samples} expert + {ds.num_samples - base.num_samples} DAgger samples", flush=True)

    # --- retrain from scratch on the aggregate, then evaluate ------------------------------------------------
    t1 = time.perf_counter()
    result = train(agg, cfg.train, out / "train")
    print(f"trained in {time.perf_counter() - t1:.0f} s: best val loss {result.best_val_loss}", flush=True)
    session = onnx_session(export_onnx(load_checkpoint(result.checkpoints["command"])[0], out / "round1.onnx"))
    wanted = [s.name for s in cfg.eval.splits]
    e_scenes, e_tasks, _, _ = prepare_targets(cfg, wanted, args.artifacts)
    eparams = dataclasses.replace(cfg.eval, trials_per_split=args.trials, video_trials=0)
    trials = []
    for name, ts in e_tasks.items():
        trials += evaluate({"policy": PolicyController(PolicyRuntime(session, cfg.runtime))}, {name: ts}, setup, eparams)
    summary = summarize(trials)
    print("\n" + markdown_table(summary))
    load1 = os.getloadavg()
    print(f"load average before {tuple(round(v, 2) for v in load0)}, after {tuple(round(v, 2) for v in load1)}")
    extra = {"beta": args.beta, "dagger_stats": stats, "round_outcomes": outcomes, "expert_samples": base.num_samples,
             "aggregate_samples": ds.num_samples, "best_val_loss": result.best_val_loss, "loadavg": [load0, load1]}
    write_report(trials, out / "report", e_scenes, fps=cfg.drone.control_hz, goal_radius=cfg.sim.goal_radius, extra=extra)
    (out / "round.json").write_text(json.dumps(extra, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
