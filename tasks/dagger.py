"""DAgger stages (Ross et al. 2011), one round k at a time: `dagger_fly` per (round, training target) flies the
policy of round k-1 from randomised starts in that target, and the tree expert relabels every visited state; the
plan then feeds its windows to the shard stage (source k), aggregates them with the expert shards and every earlier
round's, and trains warm from round k-1's checkpoint (`tasks.training`, role `init`).

A round's flights start as the evaluation's do (hovering eval.start_distance from the object, facing it) but on a
seed stream of their own ("dagger", the target, the round), so never on an evaluation start. `held_out` more starts
are flown by the policy alone and only counted: the round's closed-loop goal rate on training targets.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tasks.planning import seed_sequence
from tasks.scene import centroid_query, load_centroid, load_scene, text_encoder
from tasks.stage import Node, Stage, StageContext, drop, node

if TYPE_CHECKING:  # the signatures' types only
    from singer_core.control.params import MPCParams, TreeExpertParams
    from singer_core.dynamics.params import DroneParams
    from singer_core.evaluation import EvalTask
    from singer_core.evaluation.dagger_params import DaggerParams
    from singer_core.evaluation.params import EvalParams
    from singer_core.perception.params import PerceptionParams
    from singer_core.planning.params import TrajectoryParams
    from singer_core.policy.params import RuntimeParams
    from singer_core.render.camera import CameraParams
    from singer_core.render.params import RenderParams
    from singer_core.scene.gaussian_scene import GaussianScene
    from singer_core.semantics.params import SemanticsParams
    from singer_core.sim.params import RandomizationParams, SimParams

ROUND_IDS = 1_000_000  # round k's flights get branch / rollout ids k * ROUND_IDS + trial: clear of the expert's
# The evaluation's start and ending protocol; the rest of `eval` (splits, trial counts, its seed, videos, the rungs,
# its batch size) is the evaluation's business and stays out of the key.
_EVAL_KEEP = ("duration_s", "start_distance", "yaw_jitter_deg", "altitude", "altitude_jitter", "start_clearance",
              "still_speed", "still_rate", "still_time_s")


def _fly_slice(inputs: dict) -> dict:
    """The round's own dagger settings (its β, not `rounds` or the epochs: adding rounds keeps earlier keys), the start
    protocol, and what the flights and labels depend on (the expert's solve settings without how it is compiled)."""
    d: DaggerParams = inputs["dagger"]
    out = {k: v for k, v in inputs.items() if k not in ("dagger", "eval", "expert")}
    out["dagger"] = {"beta": d.beta_of(inputs["round"]), "starts": d.starts, "held_out": d.held_out,
                     "batch_size": d.batch_size}
    out["eval"] = {k: getattr(inputs["eval"], k) for k in _EVAL_KEEP}
    out["expert"] = drop(inputs["expert"], "codegen", "codegen_flags", "compiler", "cache_dir")
    return out


def dagger_task(scene: GaussianScene, query: str, centroid: np.ndarray, scores: np.ndarray,
                semantics: SemanticsParams) -> EvalTask:
    """The target as the round flies it: the centroid stage's goal and scores, and the object's own Gaussians located
    again as evaluation does (the centroid stage keeps only their centroid), so starts aim at its nearest surface and
    a large object whose centroid it encloses (a fountain) gets starts too."""
    from singer_core.evaluation import EvalTask
    from singer_core.semantics import label_embeddings, locate

    enc = text_encoder(semantics)
    loc = locate(scene, query, enc, semantics, label_emb=label_embeddings(scene, enc))
    return EvalTask(scene, query, centroid, scores, loc.points)


def _fly_body(ctx: StageContext, n: Node, tmp: Path) -> dict:
    """Fly, relabel, write rollouts.npz (the rollout stage's layout: `tasks.rollouts.load_rollouts`)."""
    from singer_core.control import ExpertMap, MPCExpert, TreeExpert
    from singer_core.evaluation import (
        ExpertController,
        FlightSetup,
        MixedController,
        PolicyController,
        dagger_batch,
        fly_trials,
        sample_starts,
    )
    from singer_core.planning import Tree
    from singer_core.policy.export import onnx_session
    from singer_core.policy.runtime import PolicyRuntime
    from singer_core.render import make_renderer
    from singer_core.threads import torch_threads
    from tasks.rollouts import CASADI_LOCK

    inp, k = n.inputs, n.inputs["round"]
    d: DaggerParams = inp["dagger"]
    beta = d.beta_of(k)
    sc = load_scene(ctx.input(n, "scene"))
    centroid, scores = load_centroid(ctx.input(n, "centroid"))
    query = centroid_query(ctx.input(n, "centroid"))
    tree = Tree.load(ctx.input(n, "tree") / "tree.npz")
    task = dagger_task(sc, query, centroid, scores, inp["semantics"])
    setup = FlightSetup(inp["drone"], inp["camera"], inp["render"], inp["sim"], inp["perception"],
                        inp["randomization"], ctx.device)
    params = dataclasses.replace(inp["eval"], batch_size=d.batch_size, video_trials=0)
    rng = np.random.default_rng(seed_sequence(inp["seed"], "dagger", f"{inp['fanout']}|round {k}"))
    x0, theta = sample_starts(task, setup, params, rng, d.starts + d.held_out)
    coin_seed = int(rng.integers(2**31))
    runtime = PolicyRuntime(onnx_session(ctx.input(n, "onnx") / "policy.onnx"), inp["runtime"])
    renderer = make_renderer(sc, setup.camera, setup.render, setup.device)

    def fly(make, name: str, lo: int, hi: int) -> list:
        """make(a) -> the controller of the batch starting at a (the mixture's coins get a stream per batch)."""
        out = []
        for a in range(lo, hi, d.batch_size):
            c = slice(a, min(hi, a + d.batch_size))
            out += fly_trials(make(a), task, setup, params, x0[c], theta[c], name=name, first_trial=a - lo,
                              renderer=renderer)
        return out

    t0 = time.perf_counter()
    mpc = expert = experts = None
    if beta > 0 or ctx.mpc_processes == 0:  # the stage's own expert flies (β > 0) or relabels (no worker processes)
        with CASADI_LOCK:  # the MPC is built (and, for β > 0, solved) under the lock: CasADi is not thread-safe
            mpc = MPCExpert(inp["expert"], inp["drone"])
            expert = TreeExpert(inp["tree_expert"], mpc, inp["trajectory"])
        if beta > 0:
            experts = ExpertController(expert, {(sc.name, query): tree}, inp["sim"].collision_min_opacity)

    def mixed(a: int) -> MixedController:
        return MixedController(runtime, experts, beta, seed=coin_seed + a)

    with torch_threads(ctx.threads):
        if beta > 0:
            with CASADI_LOCK:
                flights = fly(mixed, f"dagger{k}", 0, d.starts)
        else:
            flights = fly(mixed, f"dagger{k}", 0, d.starts)
        held = fly(lambda a: PolicyController(runtime), f"dagger{k} held-out", d.starts, d.starts + d.held_out)
    fly_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    solid = sc.opaque_points(inp["sim"].collision_min_opacity)
    if ctx.mpc_processes > 0:  # beside the flights, in a process of its own (tasks.mpc_pool)
        from tasks.mpc_pool import relabel_job, run_job

        batch = run_job(
            ctx.mpc_processes, relabel_job, inp["expert"], inp["drone"], inp["tree_expert"], inp["trajectory"],
            str(ctx.input(n, "tree") / "tree.npz"), solid, flights, inp["window_steps"], inp["drone"].dt)
    else:
        emap = ExpertMap.build(tree, solid)
        with CASADI_LOCK:
            batch = dagger_batch(expert, emap, flights, inp["window_steps"], inp["drone"].dt)
    relabel_s = time.perf_counter() - t1
    ids = (k * ROUND_IDS + batch.branch_ids).astype(np.int32)
    np.savez(tmp / "rollouts.npz", states=batch.states, actions=batch.actions, theta=batch.theta, t=batch.t,
             branch_ids=ids, rollout_ids=ids.copy(), start_times=batch.start_times)
    outcomes = {o: sum(t.outcome == o for t in flights) for o in sorted({t.outcome for t in flights})}
    goal = [t.outcome == "goal" for t in held]
    summary = {**batch.stats, "round": k, "beta": beta, "outcomes": outcomes,
               "held_out_goal_rate": float(np.mean(goal)) if goal else None, "held_out_flights": len(held),
               "held_out_collision_rate": float(np.mean([t.outcome == "collision" for t in held])) if held else None,
               "fly_s": round(fly_s, 2), "relabel_s": round(relabel_s, 2), "expert_codegen": None if mpc is None else mpc.compiled,
               "relabel_ms_per_label": round(1e3 * relabel_s / batch.stats["labels"], 2) if batch.stats["labels"] else None}
    summary["mlflow_run_id"] = _log_round(ctx, n, summary)
    return summary


def _log_round(ctx: StageContext, n: Node, summary: dict) -> str:
    """The round's figures as an MLflow run `dagger_fly` (tags: round, target): windows, labels, MPC failures and
    the held-out goal rate of the policy it flew (that of round k-1)."""
    import mlflow

    from tasks.tracking import mlflow_run

    tags = {"stage": n.name, "key": n.key, "dagger_round": str(summary["round"]), "target": n.inputs["fanout"],
            "onnx_key": n.upstream["onnx"]}
    with mlflow_run(n.name, ctx.resolved, tags) as run:
        mlflow.log_metrics({k: float(v) for k, v in summary.items()
                            if isinstance(v, (int, float)) and not isinstance(v, bool) and k != "round"},
                           step=summary["round"])
        return run.info.run_id


DAGGER_FLY = Stage(
    "dagger_fly", "DAgger flights + relabel", "3", "dagger",
    "dagger (the round's β, starts, held_out, batch_size), the round, eval's start protocol, semantics, drone, camera, "
    "render, sim, perception, randomization, runtime, expert (what is solved), tree_expert, trajectory, dataset.steps, "
    "seed, fan-out",
    {"onnx": "onnx", "scene": "scene", "centroid": "centroid", "tree": "tree"}, _fly_body, _fly_slice)
# dagger_fly 2: starts see the object as an object (its Gaussians located again, as evaluate_split 3 does)


def dagger_fly_node(k: int, onnx: Node, scene: Node, centroid: Node, tree: Node, dagger: DaggerParams,
                    eval_params: EvalParams, semantics: SemanticsParams, drone: DroneParams, camera: CameraParams,
                    render: RenderParams, sim: SimParams, perception: PerceptionParams,
                    randomization: RandomizationParams, runtime: RuntimeParams, expert: MPCParams, tree_expert: TreeExpertParams,
                    trajectory: TrajectoryParams, window_steps: int, seed: int, fanout: str, label: str = "") -> Node:
    """Round k (from 1) in one training target: onnx is the policy it flies (round k-1's export; the behaviour-cloned
    one for k = 1); scene, centroid, tree are the target's generation nodes."""
    inputs = {"round": k, "dagger": dagger, "eval": eval_params, "semantics": semantics, "drone": drone,
              "camera": camera, "render": render, "sim": sim, "perception": perception, "randomization": randomization,
              "runtime": runtime, "expert": expert, "tree_expert": tree_expert, "trajectory": trajectory,
              "window_steps": window_steps, "seed": seed, "fanout": fanout}
    return node(DAGGER_FLY, inputs, label, onnx=onnx, scene=scene, centroid=centroid, tree=tree)
