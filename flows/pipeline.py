"""The flows: `generate` (scenes -> ... -> dataset), `train` (history encoder -> command policy -> ONNX),
`evaluate` (every split, then the report) and `pipeline` (all of it).

Each flow takes Hydra overrides (JSON-able, so a deployment can be triggered from the Prefect UI with any
override), composes the config itself, plans the DAG (`flows.plan`), submits the nodes of its part and
summarises what was computed and what was cached. Nothing here computes: the stage bodies live in `tasks/`.
"""

from __future__ import annotations

import json
from pathlib import Path

from omegaconf import OmegaConf
from prefect import flow

from flows.config import compose_config, to_typed
from flows.plan import Plan, make_plan
from flows.progress import StageProgress
from flows.runner import execute
from singer_core.errors import SingerError
from tasks.stage import Node, StageContext
from tasks.store import StageStore


def _setup(overrides: list[str] | None) -> tuple[Plan, StageContext]:
    dcfg = compose_config(overrides)
    cfg = to_typed(dcfg)
    ctx = StageContext(str(cfg.paths.artifacts), cfg.device, cfg.runner.threads_per_worker,
                       OmegaConf.to_container(dcfg, resolve=True))
    return make_plan(cfg), ctx


def _run(plan: Plan, ctx: StageContext, nodes: list[Node], show_progress: bool, log_lines: bool,
         inline: bool) -> set[tuple[str, str]]:
    """Run `nodes` on the configured runner (in this process if `inline`); returns the (stage, key) pairs that were
    cached before."""
    store = ctx.store
    before = {(n.name, n.key) for n in nodes if store.done(n.name, n.key)}
    execute(plan.cfg, ctx, nodes, StageProgress(enabled=show_progress, lines=log_lines), inline=inline)
    return before


# --- summaries -----------------------------------------------------------------------------------
def generation_summary(plan: Plan, store: StageStore, before: set) -> dict:
    per_stage: dict[str, dict[str, int]] = {}
    for n in plan.generation():
        d = per_stage.setdefault(n.name, {"computed": 0, "cached": 0})
        d["cached" if (n.name, n.key) in before else "computed"] += 1
    rec = store.record("dataset", plan.dataset.key)
    rollouts = [store.record("rollouts", n.key)["summary"] for tp in plan.targets for n in tp.rollouts]
    stats = {k: sum(r.get(k, 0) for r in rollouts) for k in
             ("attempted", "kept", "discarded_collision", "discarded_out_of_bounds", "discarded_diverged",
              "mpc_solves", "mpc_failures")}
    return {"stages": per_stage, "dataset": rec["summary"], "dataset_key": plan.dataset.key,
            "dataset_path": str(store.path("dataset", plan.dataset.key) / "dataset.zarr"), "rollouts": stats}


def learning_summary(plan: Plan, store: StageStore, before: set) -> dict:
    return {n.name: {"key": n.key, "cached": (n.name, n.key) in before, **store.record(n.name, n.key)["summary"]}
            for n in plan.learning}


def evaluation_summary(plan: Plan, store: StageStore, before: set) -> dict:
    """The report's record, with each split stage's key and whether it was cached."""
    *splits, report = plan.evaluation
    return {"key": report.key, "cached": (report.name, report.key) in before,
            "splits": {s.inputs["split"].name: {"key": s.key, "cached": (s.name, s.key) in before} for s in splits},
            **store.record(report.name, report.key)["summary"]}


# --- flows ---------------------------------------------------------------------------------------
@flow(name="generate", log_prints=True)
def generate_flow(overrides: list[str] | None = None, show_progress: bool = False, log_lines: bool = False,
                  inline: bool = False) -> dict:
    """Generate (or reuse) the expert dataset of the composed config; returns a summary."""
    plan, ctx = _setup(overrides)
    before = _run(plan, ctx, plan.generation(), show_progress, log_lines, inline)
    return generation_summary(plan, ctx.store, before)


@flow(name="train", log_prints=True)
def train_flow(overrides: list[str] | None = None, show_progress: bool = False, log_lines: bool = False,
               inline: bool = False) -> dict:
    """Train SV-Net (both stages) on the dataset the config generates, and export it to ONNX."""
    plan, ctx = _setup(overrides)
    if not ctx.store.done("dataset", plan.dataset.key):
        raise SingerError(f"the dataset for this config ({plan.dataset.key}) does not exist yet; run `singer generate` "
                          "with the same overrides first, or `singer run` for the whole pipeline")
    before = _run(plan, ctx, plan.learning, show_progress, log_lines, inline)
    return {"learn": learning_summary(plan, ctx.store, before)}


@flow(name="evaluate", log_prints=True)
def evaluate_flow(overrides: list[str] | None = None, show_progress: bool = False, log_lines: bool = False,
                  inline: bool = False) -> dict:
    """Evaluate the policy the config trains (it must exist: `singer train` first)."""
    plan, ctx = _setup(overrides)
    if not ctx.store.done("onnx", plan.onnx.key):
        raise SingerError("no trained policy for this config yet; run `singer train` (or `singer run`) with the same "
                          "overrides first")
    before = _run(plan, ctx, plan.evaluation, show_progress, log_lines, inline)
    out = evaluation_summary(plan, ctx.store, before)
    (Path(ctx.artifacts) / "last_evaluation.json").write_text(json.dumps(out, indent=1))
    return out


@flow(name="pipeline", log_prints=True)
def pipeline_flow(overrides: list[str] | None = None, show_progress: bool = False, log_lines: bool = False,
                  inline: bool = False) -> dict:
    """The whole DAG: generate -> train -> export -> evaluate -> report.

    Args:
        overrides: Hydra overrides composed over conf/, as on the command line, one per item, e.g.
            ["experiment=smoke", "train.lr=3e-4", "runner=dask"].
        show_progress: progress bars on this process's terminal (the CLI's; off for deployments).
        log_lines: without bars, one line per finished stage instance on stderr (a run under nohup, CI, a scheduler).
        inline: run the stages in this process, without Prefect (as runner=inline does), whatever the runner.
    """
    plan, ctx = _setup(overrides)
    before = _run(plan, ctx, plan.nodes(), show_progress, log_lines, inline)
    out = generation_summary(plan, ctx.store, before)
    out["learn"] = learning_summary(plan, ctx.store, before)
    out["evaluate"] = evaluation_summary(plan, ctx.store, before)
    return out


FLOWS = {"generate": generate_flow, "train": train_flow, "evaluate": evaluate_flow, "pipeline": pipeline_flow}
_NODES = {"generate": Plan.generation, "train": lambda p: p.learning, "evaluate": lambda p: p.evaluation,
          "pipeline": Plan.nodes}


def nodes_of(name: str):
    """plan -> the nodes the flow `name` runs."""
    return _NODES[name]
