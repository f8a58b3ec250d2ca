"""The `generate` flow: config -> scenes -> centroids -> trees -> trajectories -> rollouts ->
render + perceive -> shards -> dataset, fanned out per (scene, query) and per batch of branches.

The flow takes Hydra overrides (JSON-able), so a deployment can be triggered from the Prefect UI
with any override; it composes the config itself.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import OmegaConf
from prefect import flow
from prefect.futures import wait

from flows.config import SingerConfig, compose_config, to_typed
from flows.plan import GeneratePlan, plan_generate, rollout_inputs
from flows.progress import StageProgress
from flows.runner import stage_runner
from tasks import generate as T
from tasks.store import StageStore


def submit_generate(cfg: SingerConfig, resolved: dict, progress: StageProgress | None = None) -> tuple[GeneratePlan, object]:
    """Submit every generation task of the plan; returns the plan and the dataset future."""
    art = str(Path(cfg.paths.artifacts))
    plan = plan_generate(cfg)
    low, high = cfg.drone.u_min.tolist(), cfg.drone.u_max.tolist()
    scene_f: dict[str, object] = {}
    shard_fs = []
    for tp in plan.targets:
        if tp.scene not in scene_f:
            scene_f[tp.scene] = T.scene_task.submit(art, plan.specs[tp.scene_name])
        fan = f"{tp.scene_name}|{tp.query}"
        c = T.centroid_task.submit(art, tp.scene, tp.query, cfg.semantics, wait_for=[scene_f[tp.scene]])
        tr = T.tree_task.submit(art, tp.scene, tp.centroid, plan.inputs["tree"](fan), wait_for=[c])
        tj = T.trajectories_task.submit(art, tp.scene, tp.centroid, tp.tree, plan.inputs["trajectory"], wait_for=[tr])
        ro_in = rollout_inputs(cfg, fan)
        for b, rk, pk in zip(tp.batches, tp.rollouts, tp.perceive):
            r = T.rollouts_task.submit(art, tp.scene, tp.trajectories, ro_in, b, wait_for=[tj])
            p = T.perceive_task.submit(art, tp.scene, tp.centroid, rk, plan.inputs["perceive"], cfg.device,
                                       cfg.runner.threads_per_worker, wait_for=[r])
            s = T.shard_task.submit(art, rk, pk, cfg.dataset, {"scene": tp.scene_name, "query": tp.query}, low, high,
                                    wait_for=[p])
            shard_fs.append(s)
            if progress:
                progress.track(r, "rollouts"), progress.track(p, "perceive"), progress.track(s, "shard")
        if progress:
            progress.track(c, "centroid"), progress.track(tr, "tree"), progress.track(tj, "trajectories")
    shards = [s for tp in plan.targets for s in tp.shards]
    ds = T.dataset_task.submit(art, shards, cfg.dataset, resolved, wait_for=shard_fs)
    if progress:
        for f in scene_f.values():
            progress.track(f, "scene")
        progress.track(ds, "dataset")
    return plan, ds


def summarize(plan: GeneratePlan, store: StageStore, before: set) -> dict:
    keys = plan.stage_keys()
    per_stage: dict[str, dict[str, int]] = {}
    for st, k, _ in keys:
        d = per_stage.setdefault(st, {"computed": 0, "cached": 0})
        d["cached" if (st, k) in before else "computed"] += 1
    rec = store.record("dataset", plan.dataset)
    rollouts = [store.record("rollouts", k)["summary"] for tp in plan.targets for k in tp.rollouts]
    stats = {k: sum(r.get(k, 0) for r in rollouts) for k in
             ("attempted", "kept", "discarded_collision", "discarded_out_of_bounds", "discarded_diverged",
              "mpc_solves", "mpc_failures")}
    return {"stages": per_stage, "dataset": rec["summary"], "dataset_key": plan.dataset,
            "dataset_path": str(store.path("dataset", plan.dataset) / "dataset.zarr"), "rollouts": stats}


@flow(name="generate", log_prints=True)
def generate_flow(overrides: list[str] | None = None, show_progress: bool = False) -> dict:
    """Generate (or reuse) the expert dataset of the composed config; returns a summary."""
    dcfg = compose_config(overrides)
    cfg = to_typed(dcfg)
    store = StageStore(cfg.paths.artifacts)
    plan = plan_generate(cfg)
    before = {(st, k) for st, k, _ in plan.stage_keys() if store.done(st, k)}
    progress = StageProgress(enabled=show_progress)
    with stage_runner(cfg), progress:
        _, ds = submit_generate(cfg, OmegaConf.to_container(dcfg, resolve=True), progress)
        progress.drain()
        wait([ds])
        ds.result()
    return summarize(plan, store, before)
