"""Evaluation, fanned out: one `evaluate_split` stage per split flies the exported policy and the classical
baseline in closed loop (same starts and θ for both), then the `evaluate` stage reads every split's trials
and writes the report (JSON, markdown table, bar chart, trajectory plots, MP4), logged to MLflow.

A split's key covers only what it flies (its targets, their scenes, the shared protocol and the policy), so
adding or changing one split re-flies only that split; the report re-runs whenever any split changed.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from omegaconf import OmegaConf
from prefect import flow, task

from flows.config import SingerConfig, compose_config, load_scene_spec, to_typed
from flows.progress import StageProgress
from flows.runner import stage_runner
from singer_core.errors import SingerError
from tasks.store import StageStore, stage_key

VERSION = "2"  # 2: the report of per-split stages
SPLIT_VERSION = "1"


def _shared_slice(cfg: SingerConfig) -> dict:
    """What every split's flights depend on besides its own targets: the protocol, models and simulator."""
    protocol = {k: v for k, v in dataclasses.asdict(cfg.eval).items() if k != "splits"}
    return {"eval": protocol, "baseline": cfg.baseline, "semantics": cfg.semantics, "drone": cfg.drone,
            "camera": cfg.camera, "render": cfg.render, "sim": cfg.sim, "perception": cfg.perception,
            "randomization": cfg.randomization, "runtime": cfg.runtime}


def _split(cfg: SingerConfig, name: str):
    for s in cfg.eval.splits:
        if s.name == name:
            return s
    raise SingerError(f"eval.splits has no split named '{name}'; the splits are {[s.name for s in cfg.eval.splits]}")


def split_slice(cfg: SingerConfig, name: str) -> dict:
    split = _split(cfg, name)
    specs = {t.scene: load_scene_spec(t.scene) for t in split.targets}
    return {**_shared_slice(cfg), "split": split, "scenes": specs}


def split_key(cfg: SingerConfig, onnx: str, name: str) -> str:
    return stage_key("evaluate_split", SPLIT_VERSION, split_slice(cfg, name), {"onnx": onnx})


def split_keys(cfg: SingerConfig, onnx: str) -> dict[str, str]:
    """split name -> its stage key, in eval.splits order."""
    if not cfg.eval.splits:
        raise SingerError("eval.splits is empty; define at least one split in conf/eval/")
    return {s.name: split_key(cfg, onnx, s.name) for s in cfg.eval.splits}


def _report_slice(cfg: SingerConfig) -> dict:
    return {"splits": [s.name for s in cfg.eval.splits], "goal_radius": cfg.sim.goal_radius,
            "fps": cfg.drone.control_hz}


def _report_upstream(splits: dict[str, str]) -> dict[str, str]:
    return {f"split:{name}": k for name, k in splits.items()}


def eval_key(cfg: SingerConfig, onnx: str, splits: dict[str, str] | None = None) -> str:
    """Key of the report stage (named `evaluate`: its folder holds metrics.json and report.md); splits: the
    split keys when the caller has them already."""
    return stage_key("evaluate", VERSION, _report_slice(cfg), _report_upstream(splits or split_keys(cfg, onnx)))


def learn_and_evaluate_keys(cfg: SingerConfig, learn_keys: dict) -> dict:
    """{"evaluate_split:<name>": key per split, "evaluate": the report's key}."""
    splits = split_keys(cfg, learn_keys["onnx"])
    return {**{f"evaluate_split:{n}": k for n, k in splits.items()},
            "evaluate": eval_key(cfg, learn_keys["onnx"], splits)}


def run_evaluate_split(cfg: SingerConfig, onnx: str, name: str) -> dict:
    """Fly one split's trials with the policy and the baseline; trials.json / trials.npz in its stage folder."""
    from flows.scenes import get_scene
    from singer_core.control.baseline import BaselineController
    from singer_core.evaluation import FlightSetup, PolicyController, evaluate, prepare_task, save_trials, summarize
    from singer_core.policy.export import onnx_session
    from singer_core.policy.runtime import PolicyRuntime
    from singer_core.semantics import make_encoder
    from singer_core.threads import torch_threads

    store = StageStore(cfg.paths.artifacts)
    key = split_key(cfg, onnx, name)
    if store.done("evaluate_split", key):
        return store.record("evaluate_split", key)

    def write(tmp: Path) -> dict:
        encoder = make_encoder(cfg.semantics, "cpu")
        scenes, tasks = {}, []
        for t in _split(cfg, name).targets:
            if t.scene not in scenes:
                scenes[t.scene] = get_scene(load_scene_spec(t.scene), Path(cfg.paths.artifacts))
            tasks.append(prepare_task(scenes[t.scene], t.query, encoder, cfg.semantics))
        session = onnx_session(store.path("onnx", onnx) / "policy.onnx")
        controllers = {"policy": PolicyController(PolicyRuntime(session, cfg.runtime)),
                       "baseline": BaselineController(cfg.baseline, cfg.drone, cfg.camera)}
        setup = FlightSetup(cfg.drone, cfg.camera, cfg.render, cfg.sim, cfg.perception, cfg.randomization, cfg.device)
        with torch_threads(cfg.runner.threads_per_worker):  # splits fly side by side, as the render stages do
            trials = evaluate(controllers, {name: tasks}, setup, cfg.eval)
        save_trials(trials, tmp)
        rates = {ctrl: {o: r["rate"] for o, r in m["outcomes"].items()} for ctrl, m in summarize(trials)[name].items()}
        return {"split": name, "trials": len(trials), "outcome_rates": rates}

    return store.publish("evaluate_split", key, write, split_slice(cfg, name), {"onnx": onnx})


def run_evaluate(cfg: SingerConfig, onnx: str, resolved: dict) -> dict:
    """The report over every split's trials (each split stage must be done)."""
    import mlflow

    from flows.scenes import get_scene
    from singer_core.evaluation import load_trials, summarize, write_report
    from singer_core.evaluation.report import markdown_table
    from tasks.learn import _mlflow_run

    store = StageStore(cfg.paths.artifacts)
    splits = split_keys(cfg, onnx)
    key = eval_key(cfg, onnx, splits)
    if store.done("evaluate", key):
        return store.record("evaluate", key)
    missing = [n for n, k in splits.items() if not store.done("evaluate_split", k)]
    if missing:
        raise SingerError(f"the report needs every split flown first; missing: {missing}")

    def write(tmp: Path) -> dict:
        trials = [t for k in splits.values() for t in load_trials(store.path("evaluate_split", k))]
        names = {t.scene for s in cfg.eval.splits for t in s.targets}
        scenes = {}
        for n in sorted(names):
            sc = get_scene(load_scene_spec(n), Path(cfg.paths.artifacts))
            scenes[sc.name] = sc
        files = write_report(trials, tmp, scenes=scenes, fps=cfg.drone.control_hz, goal_radius=cfg.sim.goal_radius)
        summary = summarize(trials)
        table = markdown_table(summary)
        with _mlflow_run("evaluate", resolved, {"stage": "evaluate", "key": key, "onnx_key": onnx}) as run:
            for split, per in summary.items():
                for ctrl, m in per.items():
                    for group in ("outcomes", "flags"):
                        for metric, v in m.get(group, {}).items():
                            if isinstance(v, dict) and "rate" in v:
                                mlflow.log_metric(f"{split}/{ctrl}/{metric}", float(v["rate"]))
            for group in files.values():
                for f in group:
                    mlflow.log_artifact(f, artifact_path="report")
            run_id = run.info.run_id
        return {"table": table, "report": str(store.path("evaluate", key) / "report.md"), "mlflow_run_id": run_id,
                "trials": len(trials)}

    return store.publish("evaluate", key, write, _report_slice(cfg), _report_upstream(splits))


def _split_gate(_ctx, p: dict) -> str | None:
    key = split_key(p["cfg"], p["onnx"], p["name"])
    return f"evaluate_split-{key}" if StageStore(p["cfg"].paths.artifacts).done("evaluate_split", key) else None


def _gate(_ctx, p: dict) -> str | None:
    cfg: SingerConfig = p["cfg"]
    key = eval_key(cfg, p["onnx"])
    return f"evaluate-{key}" if StageStore(cfg.paths.artifacts).done("evaluate", key) else None


@task(name="evaluate split", cache_key_fn=_split_gate)
def evaluate_split_task(cfg: SingerConfig, onnx: str, name: str) -> dict:
    return run_evaluate_split(cfg, onnx, name)


@task(name="report", cache_key_fn=_gate)
def evaluate_task(cfg: SingerConfig, onnx: str, resolved: dict) -> dict:
    return run_evaluate(cfg, onnx, resolved)


def submit_evaluate(cfg: SingerConfig, resolved: dict, learn_keys: dict, wait_for: list, progress: StageProgress):
    splits = [evaluate_split_task.submit(cfg, learn_keys["onnx"], s.name, wait_for=wait_for) for s in cfg.eval.splits]
    for f in splits:
        progress.track(f, "evaluate_split")
    f = evaluate_task.submit(cfg, learn_keys["onnx"], resolved, wait_for=splits)
    progress.track(f, "evaluate")
    return f


def evaluate_summary(store: StageStore, keys: dict, before: set) -> dict:
    """The report's record, with each split stage's key and whether it was cached (keys, before: as
    `learn_and_evaluate_keys` names them)."""
    k = keys["evaluate"]
    rec = store.record("evaluate", k)
    splits = {st.split(":", 1)[1]: {"key": sk, "cached": (st, sk) in before}
              for st, sk in keys.items() if st.startswith("evaluate_split:")}
    return {"key": k, "cached": ("evaluate", k) in before, "splits": splits, **rec["summary"]}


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
    before = {(st, k) for st, k in ek.items() if store.done(st.split(":")[0], k)}
    progress = StageProgress(enabled=show_progress)
    with stage_runner(cfg), progress:
        submit_evaluate(cfg, OmegaConf.to_container(dcfg, resolve=True), keys, [], progress)
        progress.drain()
    out = evaluate_summary(store, ek, before)
    (Path(cfg.paths.artifacts) / "last_evaluation.json").write_text(json.dumps(out, indent=1))
    return out
