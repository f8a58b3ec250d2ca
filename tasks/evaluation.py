"""Evaluation stages, fanned out: one `evaluate_split` per split flies the exported policy and the classical
baseline in closed loop (same starts and θ for both), then the report (`evaluate`) reads every split's trials
and writes JSON, a markdown table, a bar chart, trajectory plots and an MP4, logged to MLflow.

A split's key covers only what it flies (its targets, their scenes, the shared protocol and the policy), so
adding or changing one split re-flies only that split; the report re-runs whenever any split changed.
"""

from __future__ import annotations

from pathlib import Path

from singer_core.control.baseline import BaselineParams
from singer_core.dynamics import DroneParams
from singer_core.evaluation.closed_loop import EvalParams, EvalSplit
from singer_core.perception.semantic_field import PerceptionParams
from singer_core.policy.runtime import RuntimeParams
from singer_core.render.camera import CameraParams
from singer_core.render.params import RenderParams
from singer_core.scene.spec import SceneSpec
from singer_core.semantics import SemanticsParams
from singer_core.sim import SimParams
from singer_core.sim.rollouts import RandomizationParams
from tasks.scene import get_scene, text_encoder
from tasks.stage import Node, Stage, StageContext, drop, node


# --- one split -----------------------------------------------------------------------------------
def _split_slice(inputs: dict) -> dict:
    return {**inputs, "eval": drop(inputs["eval"], "splits")}  # the other splits are not this one's business


def _split_body(ctx: StageContext, n: Node, tmp: Path) -> dict:
    """Fly one split's trials with the policy and the baseline; trials.json / trials.npz in the stage folder."""
    from singer_core.control.baseline import BaselineController
    from singer_core.evaluation import FlightSetup, PolicyController, evaluate, prepare_task, save_trials, summarize
    from singer_core.policy.export import onnx_session
    from singer_core.policy.runtime import PolicyRuntime
    from singer_core.threads import torch_threads

    inp = n.inputs
    split: EvalSplit = inp["split"]
    encoder = text_encoder(inp["semantics"])
    scenes, tasks = {}, []
    for t in split.targets:
        if t.scene not in scenes:
            scenes[t.scene] = get_scene(inp["scenes"][t.scene], ctx)
        tasks.append(prepare_task(scenes[t.scene], t.query, encoder, inp["semantics"]))
    session = onnx_session(ctx.input(n, "onnx") / "policy.onnx")
    controllers = {"policy": PolicyController(PolicyRuntime(session, inp["runtime"])),
                   "baseline": BaselineController(inp["baseline"], inp["drone"], inp["camera"])}
    setup = FlightSetup(inp["drone"], inp["camera"], inp["render"], inp["sim"], inp["perception"], inp["randomization"],
                        ctx.device)
    with torch_threads(ctx.threads):  # splits fly side by side, as the render stages do
        trials = evaluate(controllers, {split.name: tasks}, setup, inp["eval"])
    save_trials(trials, tmp)
    rates = {ctrl: {o: r["rate"] for o, r in m["outcomes"].items()} for ctrl, m in summarize(trials)[split.name].items()}
    return {"split": split.name, "trials": len(trials), "outcome_rates": rates}


EVALUATE_SPLIT = Stage(
    "evaluate_split", "evaluate split", "1", "evaluation",
    "eval (without splits), the split, its scenes' specs, baseline, semantics, drone, camera, render, sim, perception, "
    "randomization, runtime", {"onnx": "onnx"}, _split_body, _split_slice)


def split_node(onnx: Node, split: EvalSplit, scenes: dict[str, SceneSpec], eval_params: EvalParams,
               baseline: BaselineParams, semantics: SemanticsParams, drone: DroneParams, camera: CameraParams,
               render: RenderParams, sim: SimParams, perception: PerceptionParams, randomization: RandomizationParams,
               runtime: RuntimeParams) -> Node:
    """scenes: the spec of every scene the split flies in, by name."""
    inputs = {"eval": eval_params, "baseline": baseline, "semantics": semantics, "drone": drone, "camera": camera,
              "render": render, "sim": sim, "perception": perception, "randomization": randomization,
              "runtime": runtime, "split": split, "scenes": scenes}
    return node(EVALUATE_SPLIT, inputs, f"split {split.name}", onnx=onnx)


# --- the report over every split -----------------------------------------------------------------
def split_role(name: str) -> str:
    return f"split:{name}"


def _report_slice(inputs: dict) -> dict:
    return {k: inputs[k] for k in ("splits", "goal_radius", "fps")}  # scene specs are in the splits' keys already


def _report_body(ctx: StageContext, n: Node, tmp: Path) -> dict:
    from singer_core.evaluation import load_trials, summarize, write_report
    from singer_core.evaluation.report import markdown_table
    from tasks.tracking import log_evaluation

    inp = n.inputs
    trials = [t for name in inp["splits"] for t in load_trials(ctx.input(n, split_role(name)))]
    scenes = {}
    for name in sorted(inp["scenes"]):
        sc = get_scene(inp["scenes"][name], ctx)
        scenes[sc.name] = sc
    files = write_report(trials, tmp, scenes=scenes, fps=inp["fps"], goal_radius=inp["goal_radius"])
    summary = summarize(trials)
    run_id = log_evaluation(summary, files, ctx.resolved, {"stage": "evaluate", "key": n.key, "onnx_key": inp["onnx"]})
    return {"table": markdown_table(summary), "report": str(ctx.store.path(n.name, n.key) / "report.md"),
            "mlflow_run_id": run_id, "trials": len(trials)}


REPORT = Stage("evaluate", "report", "2", "evaluation", "the split names, sim.goal_radius, drone.control_hz (video fps)",
               {"split:*": "evaluate_split"}, _report_body, _report_slice)
# evaluate 2: the report of per-split stages


def report_node(splits: list[Node], onnx: Node, scenes: dict[str, SceneSpec], goal_radius: float, fps: float) -> Node:
    """splits: the split nodes in eval.splits order; scenes: the spec of every scene they fly in (for the plots)."""
    names = [s.inputs["split"].name for s in splits]
    inputs = {"splits": names, "goal_radius": goal_radius, "fps": fps, "scenes": scenes, "onnx": onnx.key}
    return node(REPORT, inputs, "report", **{split_role(name): s for name, s in zip(names, splits)})
