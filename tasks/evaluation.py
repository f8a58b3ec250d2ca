"""Evaluation stages, fanned out: one `evaluate_split` per split flies the exported policy and the classical
baseline in closed loop (same starts and θ for both), then the report (`evaluate`) reads every split's trials
and writes JSON, a markdown table, a bar chart, trajectory plots and an MP4, logged to MLflow.

A split's key covers only what it flies (its targets, their scenes, the shared protocol and the policy), so
adding or changing one split re-flies only that split; the report re-runs whenever any split changed.
"""

from __future__ import annotations

from pathlib import Path

from singer_core.control.params import BaselineParams, MPCParams, TreeExpertParams
from singer_core.dynamics import DroneParams
from singer_core.errors import ConfigError
from singer_core.evaluation.params import EvalParams, EvalSplit
from singer_core.perception.params import PerceptionParams
from singer_core.planning.params import TrajectoryParams
from singer_core.policy.params import RuntimeParams
from singer_core.render.camera import CameraParams
from singer_core.render.params import RenderParams
from singer_core.scene.spec import SceneParams
from singer_core.semantics import SemanticsParams
from singer_core.sim import SimParams
from singer_core.sim.params import RandomizationParams
from tasks.scene import get_scene, text_encoder
from tasks.stage import Node, Stage, StageContext, drop, node, run_stage


# --- one split -----------------------------------------------------------------------------------
def _split_slice(inputs: dict) -> dict:
    out = {**inputs, "eval": drop(inputs["eval"], "splits")}  # the other splits are not this one's business
    out.pop("tree_chains", None)  # upstream nodes: their keys are the node's upstream already
    out.pop("state_chain", None)
    if "expert" in out:
        out["expert"] = drop(inputs["expert"], "codegen", "codegen_flags", "compiler", "cache_dir")  # how, not what
    return out


def _expert(ctx: StageContext, n: Node):
    """The evaluation's expert rung: the privileged tree expert over each target's RRT* tree (the tree stage's output:
    for a training target the very tree its demonstrations came from)."""
    from singer_core.control import MPCExpert, TreeExpert
    from singer_core.evaluation import ExpertController
    from singer_core.planning import Tree

    inp = n.inputs
    for chain in inp["tree_chains"]:  # normally run before (they are in the plan); `singer evaluate` alone builds them
        for m in chain:
            run_stage(m, ctx)
    trees = {(inp["scenes"][t.scene].name, t.query): Tree.load(ctx.input(n, tree_role(i)) / "tree.npz")
             for i, t in enumerate(inp["split"].targets)}
    expert = TreeExpert(inp["tree_expert"], MPCExpert(inp["expert"], inp["drone"]), inp["trajectory"])
    return ExpertController(expert, trees, inp["sim"].collision_min_opacity)


def _state_policy(ctx: StageContext, n: Node):
    """The policy_state rung: the state policy's ONNX through the on-board runtime, fed the true body-frame goal."""
    from singer_core.evaluation import StatePolicyController
    from singer_core.policy.export import onnx_session
    from singer_core.policy.runtime import PolicyRuntime

    for m in n.inputs["state_chain"]:  # normally run before (they are in the plan); `singer evaluate` alone trains them
        run_stage(m, ctx)
    return StatePolicyController(PolicyRuntime(onnx_session(ctx.input(n, "onnx_state") / "policy.onnx"),
                                               n.inputs["runtime"]))


def _split_body(ctx: StageContext, n: Node, tmp: Path) -> dict:
    """Fly one split's trials with every controller of eval.controllers on the same starts and θ; trials.json /
    trials.npz in the stage folder. The expert flies apart, holding the CasADi lock (its MPC is not thread-safe)."""
    from singer_core.control.baseline import BaselineController
    from singer_core.evaluation import FlightSetup, PolicyController, evaluate, prepare_task, save_trials, summarize
    from singer_core.policy.export import onnx_session
    from singer_core.policy.runtime import PolicyRuntime
    from singer_core.threads import torch_threads
    from tasks.rollouts import CASADI_LOCK

    inp = n.inputs
    split: EvalSplit = inp["split"]
    wanted = inp["eval"].controllers
    encoder = text_encoder(inp["semantics"])
    scenes, tasks = {}, []
    for t in split.targets:
        if t.scene not in scenes:
            scenes[t.scene] = get_scene(inp["scenes"][t.scene], ctx)
        tasks.append(prepare_task(scenes[t.scene], t.query, encoder, inp["semantics"]))
    controllers = {}
    if "policy_state" in wanted:
        controllers["policy_state"] = _state_policy(ctx, n)
    if "policy" in wanted:
        controllers["policy"] = PolicyController(PolicyRuntime(onnx_session(ctx.input(n, "onnx") / "policy.onnx"),
                                                               inp["runtime"]))
    if "baseline" in wanted:
        controllers["baseline"] = BaselineController(inp["baseline"], inp["drone"], inp["camera"])
    setup = FlightSetup(inp["drone"], inp["camera"], inp["render"], inp["sim"], inp["perception"], inp["randomization"],
                        ctx.device)
    trials = []
    if "expert" in wanted:
        with CASADI_LOCK:
            trials += evaluate({"expert": _expert(ctx, n)}, {split.name: tasks}, setup, inp["eval"])
    if controllers:
        with torch_threads(ctx.threads):  # splits fly side by side, as the render stages do
            trials += evaluate(controllers, {split.name: tasks}, setup, inp["eval"])
    order = {c: i for i, c in enumerate(wanted)}
    trials.sort(key=lambda t: order[t.controller])  # eval.controllers order, every controller's trials in trial order
    save_trials(trials, tmp)
    rates = {ctrl: {o: r["rate"] for o, r in m["outcomes"].items()} for ctrl, m in summarize(trials)[split.name].items()}
    return {"split": split.name, "trials": len(trials), "outcome_rates": rates}


EVALUATE_SPLIT = Stage(
    "evaluate_split", "evaluate split", "4", "evaluation",
    "eval (without splits), the split, its scenes' specs, baseline, semantics, drone, camera, render, sim, perception, "
    "randomization, runtime; with the expert rung also expert, tree_expert, trajectory; with policy_state its policy",
    {"onnx": "onnx", "onnx_state": "onnx_state", "tree:*": "tree"}, _split_body, _split_slice)
# evaluate_split 2: the controller ladder (eval.controllers), the expert over each target's tree
# evaluate_split 3: starts see the object as an object (its nearest surface, find_viewpoint's object_points)


def tree_role(i: int) -> str:
    return f"tree:{i}"


def split_node(onnx: Node, split: EvalSplit, scenes: dict[str, SceneParams], trees: list[list[Node]], eval_params: EvalParams,
               baseline: BaselineParams, semantics: SemanticsParams, drone: DroneParams, camera: CameraParams,
               render: RenderParams, sim: SimParams, perception: PerceptionParams, randomization: RandomizationParams,
               runtime: RuntimeParams, expert: MPCParams, tree_expert: TreeExpertParams,
               trajectory: TrajectoryParams, state_chain: list[Node] | None = None) -> Node:
    """scenes: the spec of every scene the split flies in, by name; trees: each target's [scene, centroid, tree] nodes,
    in target order (the expert rung's; unused and left out of the key without it); state_chain: [state command
    policy, its ONNX export] (the policy_state rung's; needed with it, else left out of the key)."""
    inputs = {"eval": eval_params, "baseline": baseline, "semantics": semantics, "drone": drone, "camera": camera,
              "render": render, "sim": sim, "perception": perception, "randomization": randomization,
              "runtime": runtime, "split": split, "scenes": scenes}
    ups: dict[str, Node] = {"onnx": onnx}
    if "expert" in eval_params.controllers:
        inputs |= {"expert": expert, "tree_expert": tree_expert, "trajectory": trajectory, "tree_chains": trees}
        ups |= {tree_role(i): chain[-1] for i, chain in enumerate(trees)}
    if "policy_state" in eval_params.controllers:
        if not state_chain:
            raise ConfigError("eval.controllers lists policy_state but the plan made no state policy chain for it")
        inputs |= {"state_chain": state_chain}
        ups |= {"onnx_state": state_chain[-1]}
    return node(EVALUATE_SPLIT, inputs, f"split {split.name}", **ups)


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


def report_node(splits: list[Node], onnx: Node, scenes: dict[str, SceneParams], goal_radius: float, fps: float) -> Node:
    """splits: the split nodes in eval.splits order; scenes: the spec of every scene they fly in (for the plots)."""
    names = [s.inputs["split"].name for s in splits]
    inputs = {"splits": names, "goal_radius": goal_radius, "fps": fps, "scenes": scenes, "onnx": onnx.key}
    return node(REPORT, inputs, "report", **{split_role(name): s for name, s in zip(names, splits)})
