"""The `evaluate` stage: the exported policy and the classical baseline flown in closed loop on every
split (same starts and θ for both), with the report (JSON, markdown table, bar chart, trajectory
plots, MP4) logged to MLflow."""

from __future__ import annotations

import json
from pathlib import Path

from omegaconf import OmegaConf
from prefect import flow, task

from flows.config import SingerConfig, compose_config, load_scene_spec, to_typed
from flows.progress import StageProgress
from flows.runner import stage_runner
from singer_core.errors import SingerError
from tasks.store import StageStore, stage_key

VERSION = "1"


def eval_key(cfg: SingerConfig, onnx: str) -> str:
    return stage_key("evaluate", VERSION, _eval_slice(cfg), {"onnx": onnx})


def _eval_slice(cfg: SingerConfig) -> dict:
    specs = {t.scene: load_scene_spec(t.scene) for s in cfg.eval.splits for t in s.targets}
    return {"eval": cfg.eval, "baseline": cfg.baseline, "scenes": specs, "semantics": cfg.semantics,
            "drone": cfg.drone, "camera": cfg.camera, "render": cfg.render, "sim": cfg.sim,
            "perception": cfg.perception, "randomization": cfg.randomization, "runtime": cfg.runtime}


def learn_and_evaluate_keys(cfg: SingerConfig, learn_keys: dict) -> dict:
    return {"evaluate": eval_key(cfg, learn_keys["onnx"])}


def run_evaluate(cfg: SingerConfig, onnx: str, resolved: dict) -> dict:
    import mlflow

    from flows.scenes import get_scene
    from singer_core.control.baseline import BaselineController
    from singer_core.evaluation import FlightSetup, PolicyController, evaluate, prepare_task, summarize, write_report
    from singer_core.evaluation.report import markdown_table
    from singer_core.policy.export import onnx_session
    from singer_core.policy.runtime import PolicyRuntime
    from singer_core.semantics import make_encoder
    from tasks.learn import _mlflow_run

    store = StageStore(cfg.paths.artifacts)
    key = eval_key(cfg, onnx)
    if store.done("evaluate", key):
        return store.record("evaluate", key)

    def write(tmp: Path) -> dict:
        encoder = make_encoder(cfg.semantics, "cpu")
        scenes, splits = {}, {}
        for split in cfg.eval.splits:
            tasks = []
            for t in split.targets:
                if t.scene not in scenes:
                    scenes[t.scene] = get_scene(load_scene_spec(t.scene), Path(cfg.paths.artifacts))
                tasks.append(prepare_task(scenes[t.scene], t.query, encoder, cfg.semantics))
            splits[split.name] = tasks
        if not splits:
            raise SingerError("eval.splits is empty; define at least one split in conf/eval/")
        session = onnx_session(store.path("onnx", onnx) / "policy.onnx")
        controllers = {"policy": PolicyController(PolicyRuntime(session, cfg.runtime)),
                       "baseline": BaselineController(cfg.baseline, cfg.drone, cfg.camera)}
        setup = FlightSetup(cfg.drone, cfg.camera, cfg.render, cfg.sim, cfg.perception, cfg.randomization, cfg.device)
        trials = evaluate(controllers, splits, setup, cfg.eval)
        files = write_report(trials, tmp, scenes={s.name: s for s in scenes.values()}, goal_radius=cfg.sim.goal_radius)
        summary = summarize(trials)
        table = markdown_table(summary)
        with _mlflow_run("evaluate", resolved, {"stage": "evaluate", "key": key, "onnx_key": onnx}) as run:
            for split, per in summary.items():
                for ctrl, m in per.items():
                    for group in ("outcomes", "flags"):
                        for name, v in m.get(group, {}).items():
                            if isinstance(v, dict) and "rate" in v:
                                mlflow.log_metric(f"{split}/{ctrl}/{name}", float(v["rate"]))
            for group in files.values():
                for f in group:
                    mlflow.log_artifact(f, artifact_path="report")
            run_id = run.info.run_id
        return {"table": table, "report": str(store.path("evaluate", key) / "report.md"), "mlflow_run_id": run_id,
                "trials": len(trials)}

    return store.publish("evaluate", key, write, _eval_slice(cfg), {"onnx": onnx})


def _gate(_ctx, p: dict) -> str | None:
    cfg: SingerConfig = p["cfg"]
    key = eval_key(cfg, p["onnx"])
    return f"evaluate-{key}" if StageStore(cfg.paths.artifacts).done("evaluate", key) else None


@task(name="evaluate + report", cache_key_fn=_gate)
def evaluate_task(cfg: SingerConfig, onnx: str, resolved: dict) -> dict:
    return run_evaluate(cfg, onnx, resolved)


def submit_evaluate(cfg: SingerConfig, resolved: dict, learn_keys: dict, wait_for: list, progress: StageProgress):
    f = evaluate_task.submit(cfg, learn_keys["onnx"], resolved, wait_for=wait_for)
    progress.track(f, "evaluate")
    return f


def evaluate_summary(store: StageStore, keys: dict, before: set) -> dict:
    k = keys["evaluate"]
    rec = store.record("evaluate", k)
    return {"key": k, "cached": ("evaluate", k) in before, **rec["summary"]}


@flow(name="evaluate", log_prints=True)
def evaluate_flow(overrides: list[str] | None = None, show_progress: bool = False) -> dict:
    """Evaluate the policy the config trains (it must exist: `singer train` first)."""
    from flows.learn import learn_keys
    from flows.plan import plan_generate

    dcfg = compose_config(overrides)
    cfg = to_typed(dcfg)
    store = StageStore(cfg.paths.artifacts)
    keys = learn_keys(cfg, plan_generate(cfg).dataset)
    if not store.done("onnx", keys["onnx"]):
        raise SingerError("no trained policy for this config yet; run `singer train` (or `singer run`) with the same "
                          "overrides first")
    ek = learn_and_evaluate_keys(cfg, keys)
    before = {("evaluate", ek["evaluate"])} if store.done("evaluate", ek["evaluate"]) else set()
    progress = StageProgress(enabled=show_progress)
    with stage_runner(cfg), progress:
        submit_evaluate(cfg, OmegaConf.to_container(dcfg, resolve=True), keys, [], progress)
        progress.drain()
    out = evaluate_summary(store, ek, before)
    (Path(cfg.paths.artifacts) / "last_evaluation.json").write_text(json.dumps(out, indent=1))
    return out
