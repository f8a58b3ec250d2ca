"""The flows: `generate` (scenes -> ... -> dataset), `train` (history encoder -> command policy -> ONNX),
`evaluate` (every split, then the report) and `pipeline` (all of it).

Each flow takes Hydra overrides (JSON-able, so a deployment can be triggered from the Prefect UI with any
override), composes the config itself, plans the DAG (`flows.plan`), submits the nodes of its part and
summarises what was computed and what was cached. Nothing here computes: the stage bodies live in `tasks/`.

A flow run is named after the preset and the overrides it ran (`quick · train.lr=3e-4`), in the Prefect UI and in
MLflow, where a flow run that computes a tracked stage is one parent run with the stage runs under it
(`tasks.tracking`).
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from omegaconf import OmegaConf
from prefect import flow

from flows.config import CONF_DIR, compose_config, to_typed
from flows.env import SWEEP_ENV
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
                       OmegaConf.to_container(dcfg, resolve=True), cfg.runner.mpc_processes)
    return make_plan(cfg), ctx


def _run(plan: Plan, ctx: StageContext, nodes: list[Node], show_progress: bool, log_lines: bool,
         inline: bool) -> set[tuple[str, str]]:
    """Run `nodes` on the configured runner (in this process if `inline`); returns the (stage, key) pairs that were
    cached before."""
    store = ctx.store
    before = {(n.name, n.key) for n in nodes if store.done(n.name, n.key)}
    execute(plan.cfg, ctx, nodes, StageProgress(enabled=show_progress, lines=log_lines), inline=inline)
    return before


# --- names and MLflow parent runs -----------------------------------------------------------------
WHERE = ("paths.", "tracking.", "hydra.")  # overrides that say where outputs go, not what ran: left out of names


@functools.lru_cache(maxsize=1)
def default_preset() -> str:
    """The `experiment` preset conf/config.yaml applies when no override names one."""
    for d in OmegaConf.to_container(OmegaConf.load(CONF_DIR / "config.yaml")).get("defaults", []):
        if isinstance(d, dict) and "experiment" in d:
            return str(d["experiment"])
    return "default"


def preset_and_changes(overrides: list[str] | None) -> tuple[str, list[str]]:
    """(the experiment preset, the other overrides but those in WHERE)."""
    preset, rest = default_preset(), []
    for o in overrides or []:
        key, _, value = o.partition("=")
        key = key.lstrip("+~")
        if key == "experiment":
            preset = value
        elif not key.startswith(WHERE):
            rest.append(o)
    return preset, rest


def run_label(overrides: list[str] | None) -> str:
    """What a run is called in the Prefect and MLflow UIs: its preset, then the overrides that made it
    (`quick · train.lr=3e-4`; just `smoke` for `experiment=smoke paths.artifacts=/tmp/a`)."""
    preset, rest = preset_and_changes(overrides)
    return f"{preset} · {' '.join(rest)}" if rest else preset


def _flow_run_name() -> str:
    """Prefect's flow run name: the run's label instead of a random adjective-animal pair."""
    from prefect.runtime import flow_run

    return run_label(flow_run.parameters.get("overrides"))


def _sweep() -> dict | None:
    """The `-m` sweep this flow run belongs to ({"id", "name", "overrides"}), if any."""
    raw = os.environ.get(SWEEP_ENV)
    if not raw:
        return None
    sweep = json.loads(raw)
    return {"id": sweep["id"], "name": run_label(sweep["overrides"]), "overrides": " ".join(sweep["overrides"])}


@contextmanager
def _tracked(flow_name: str, plan: Plan, ctx: StageContext, nodes: list[Node], overrides: list[str] | None
             ) -> Iterator[str | None]:
    """Around a flow's stages: its parent MLflow run if it computes a tracked stage (nothing, not even an MLflow
    import, when all are cached). Yields the parent's run id or None.

    The parent's scope is the training runs and, for flows that evaluate, the report: the stages of the scope that are
    cached are named as reused, so `singer evaluate` names the training run of the policy it flies."""
    from tasks.tracking import TRACKED

    store = ctx.store
    scope = [n for n in (*plan.training_nodes(), *(plan.evaluation if flow_name in ("evaluate", "pipeline") else []))
             if n.name in TRACKED]
    own = {n.key for n in nodes}
    todo = {n.name: n.key for n in scope if n.key in own and not store.done(n.name, n.key)}
    if not todo:
        yield None
        return
    from prefect.context import FlowRunContext

    from tasks import tracking

    def run_id(n: Node) -> str:
        return store.record(n.name, n.key)["summary"].get("mlflow_run_id", "") if store.done(n.name, n.key) else ""

    reused = {n.name: r for n in scope if n.name not in todo and (r := run_id(n))}
    tags = {"singer.flow": flow_name, "singer.preset": preset_and_changes(overrides)[0],
            "singer.overrides": " ".join(overrides or []), "singer.key.dataset": plan.dataset.key}
    if (fr := FlowRunContext.get()) is not None:
        tags |= {"singer.prefect_flow_run_id": str(fr.flow_run.id), "singer.prefect_flow_run": fr.flow_run.name}
    with tracking.pipeline_run(run_label(overrides), ctx.resolved, todo, reused, tags, _sweep()) as parent:
        yield parent
        tracking.adopt(parent, ctx.resolved, {n.name: r for n in scope if (r := run_id(n))})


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
    """Each training stage's record: behaviour cloning's, then each DAgger round's."""
    def rec(n: Node) -> dict:
        return {"key": n.key, "cached": (n.name, n.key) in before, **store.record(n.name, n.key)["summary"]}

    out = {n.name: rec(n) for n in (*plan.learning, *plan.state_learning)}
    for r in plan.dagger:  # "<stage> (DAgger round k)": the CLI prints one line each, as for behaviour cloning
        out |= {f"{n.name} (DAgger round {r.k})": rec(n) for n in r.learning}
    return out


def evaluation_summary(plan: Plan, store: StageStore, before: set) -> dict:
    """The report's record, with each split stage's key and whether it was cached."""
    *splits, report = plan.evaluation
    return {"key": report.key, "cached": (report.name, report.key) in before,
            "splits": {s.inputs["split"].name: {"key": s.key, "cached": (s.name, s.key) in before} for s in splits},
            **store.record(report.name, report.key)["summary"]}


# --- flows ---------------------------------------------------------------------------------------
@flow(name="generate", log_prints=True, flow_run_name=_flow_run_name)
def generate_flow(overrides: list[str] | None = None, show_progress: bool = False, log_lines: bool = False,
                  inline: bool = False) -> dict:
    """Generate (or reuse) the expert dataset of the composed config; returns a summary."""
    plan, ctx = _setup(overrides)
    before = _run(plan, ctx, plan.generation(), show_progress, log_lines, inline)
    return generation_summary(plan, ctx.store, before)


@flow(name="train", log_prints=True, flow_run_name=_flow_run_name)
def train_flow(overrides: list[str] | None = None, show_progress: bool = False, log_lines: bool = False,
               inline: bool = False) -> dict:
    """Train SV-Net (both stages) on the dataset the config generates, and export it to ONNX."""
    plan, ctx = _setup(overrides)
    if not ctx.store.done("dataset", plan.dataset.key):
        raise SingerError(f"the dataset for this config ({plan.dataset.key}) does not exist yet; run `singer generate` "
                          "with the same overrides first, or `singer run` for the whole pipeline")
    nodes = plan.training_nodes()  # behaviour cloning, then the DAgger rounds (dagger.rounds)
    with _tracked("train", plan, ctx, nodes, overrides) as parent:
        before = _run(plan, ctx, nodes, show_progress, log_lines, inline)
    return {"learn": learning_summary(plan, ctx.store, before), "mlflow_parent_run_id": parent}


@flow(name="evaluate", log_prints=True, flow_run_name=_flow_run_name)
def evaluate_flow(overrides: list[str] | None = None, show_progress: bool = False, log_lines: bool = False,
                  inline: bool = False) -> dict:
    """Evaluate the policy the config trains (it must exist: `singer train` first)."""
    plan, ctx = _setup(overrides)
    if not ctx.store.done("onnx", plan.onnx.key):
        raise SingerError("no trained policy for this config yet; run `singer train` (or `singer run`) with the same "
                          "overrides first")
    with _tracked("evaluate", plan, ctx, plan.evaluation, overrides) as parent:
        before = _run(plan, ctx, plan.evaluation, show_progress, log_lines, inline)
    out = evaluation_summary(plan, ctx.store, before) | {"mlflow_parent_run_id": parent}
    (Path(ctx.artifacts) / "last_evaluation.json").write_text(json.dumps(out, indent=1))
    return out


@flow(name="pipeline", log_prints=True, flow_run_name=_flow_run_name)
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
    nodes = plan.nodes()
    with _tracked("pipeline", plan, ctx, nodes, overrides) as parent:
        before = _run(plan, ctx, nodes, show_progress, log_lines, inline)
    out = generation_summary(plan, ctx.store, before)
    out["learn"] = learning_summary(plan, ctx.store, before)
    out["evaluate"] = evaluation_summary(plan, ctx.store, before)
    out["mlflow_parent_run_id"] = parent
    return out


FLOWS = {"generate": generate_flow, "train": train_flow, "evaluate": evaluate_flow, "pipeline": pipeline_flow}
_NODES = {"generate": Plan.generation, "train": Plan.training_nodes, "evaluate": lambda p: p.evaluation,
          "pipeline": Plan.nodes}


def nodes_of(name: str):
    """plan -> the nodes the flow `name` runs."""
    return _NODES[name]
