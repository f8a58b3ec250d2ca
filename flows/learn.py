"""The `train` flow (history encoder -> command policy -> ONNX) and the `pipeline` flow
(generate -> train -> evaluate -> report)."""

from __future__ import annotations

from omegaconf import OmegaConf
from prefect import flow

from flows.config import SingerConfig, compose_config, to_typed
from flows.generate import submit_generate, summarize
from flows.plan import plan_generate
from flows.progress import StageProgress
from flows.runner import stage_runner
from singer_core.errors import SingerError
from tasks import learn as L
from tasks.store import StageStore


def learn_keys(cfg: SingerConfig, dataset: str) -> dict[str, str]:
    """Keys of the learning stages for a dataset key (known before anything runs)."""
    hist = L.train_key("train_history", dataset, cfg.train)
    cmd = L.train_key("train_command", dataset, cfg.train, {"history": hist})
    return {"train_history": hist, "train_command": cmd, "onnx": L.onnx_key(cmd)}


def submit_learn(cfg: SingerConfig, resolved: dict, dataset: str, wait_for: list, progress: StageProgress):
    art = cfg.paths.artifacts
    keys = learn_keys(cfg, dataset)
    h = L.train_history_task.submit(art, dataset, cfg.train, cfg.device, resolved, wait_for=wait_for)
    c = L.train_command_task.submit(art, dataset, cfg.train, cfg.device, resolved, keys["train_history"],
                                    wait_for=[h])
    o = L.onnx_task.submit(art, keys["train_command"], wait_for=[c])
    progress.track(h, "train_history"), progress.track(c, "train_command"), progress.track(o, "onnx")
    return keys, o


def _learn_summary(store: StageStore, keys: dict, before: set) -> dict:
    out = {}
    for st, k in keys.items():
        rec = store.record(st, k)
        out[st] = {"key": k, "cached": (st, k) in before, **rec["summary"]}
    return out


@flow(name="train", log_prints=True)
def train_flow(overrides: list[str] | None = None, show_progress: bool = False) -> dict:
    """Train SV-Net (both stages) on the dataset the config generates, and export it to ONNX."""
    dcfg = compose_config(overrides)
    cfg = to_typed(dcfg)
    store = StageStore(cfg.paths.artifacts)
    plan = plan_generate(cfg)
    if not store.done("dataset", plan.dataset):
        raise SingerError(f"the dataset for this config ({plan.dataset}) does not exist yet; run `singer generate` "
                          "with the same overrides first, or `singer run` for the whole pipeline")
    keys = learn_keys(cfg, plan.dataset)
    before = {(st, k) for st, k in keys.items() if store.done(st, k)}
    progress = StageProgress(enabled=show_progress)
    with stage_runner(cfg), progress:
        submit_learn(cfg, OmegaConf.to_container(dcfg, resolve=True), plan.dataset, [], progress)
        progress.drain()
    return {"learn": _learn_summary(store, keys, before)}


@flow(name="pipeline", log_prints=True)
def pipeline_flow(overrides: list[str] | None = None, show_progress: bool = False) -> dict:
    """The whole DAG: generate -> train -> export -> evaluate -> report.

    Args:
        overrides: Hydra overrides composed over conf/, as on the command line, one per item, e.g.
            ["experiment=smoke", "train.lr=3e-4", "runner=dask"].
        show_progress: progress bars on this process's terminal (the CLI's; off for deployments).
    """
    from flows.evaluate import learn_and_evaluate_keys, submit_evaluate

    dcfg = compose_config(overrides)
    cfg = to_typed(dcfg)
    resolved = OmegaConf.to_container(dcfg, resolve=True)
    store = StageStore(cfg.paths.artifacts)
    plan = plan_generate(cfg)
    gen_before = {(st, k) for st, k, _ in plan.stage_keys() if store.done(st, k)}
    keys = learn_keys(cfg, plan.dataset)
    eval_keys = learn_and_evaluate_keys(cfg, keys)
    before = {(st, k) for st, k in {**keys, **eval_keys}.items() if store.done(st.split(":")[0], k)}
    progress = StageProgress(enabled=show_progress)
    with stage_runner(cfg), progress:
        _, ds = submit_generate(cfg, resolved, progress)
        _, onnx = submit_learn(cfg, resolved, plan.dataset, [ds], progress)
        submit_evaluate(cfg, resolved, keys, [onnx], progress)
        progress.drain()
    out = summarize(plan, store, gen_before)
    out["learn"] = _learn_summary(store, keys, before)
    from flows.evaluate import evaluate_summary

    out["evaluate"] = evaluate_summary(store, eval_keys, before)
    return out
