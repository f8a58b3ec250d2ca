"""Training stages: history encoder -> command policy -> ONNX export, each tracked as an MLflow run in the
project's store (only when it actually computes), nested under the pipeline's run, with the dataset as its input.

Beside them, for the evaluation's `policy_state` rung: the state command policy (the same history encoder's
checkpoint, the command head on the true body-frame goal, the goals from the training targets' centroid stages)
and its ONNX export. A diagnostic rung: its stages log no MLflow runs of their own."""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import queue
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from singer_core.data import DatasetError, VerifyReport, verify_dataset
from singer_core.policy.params import TrainParams
from tasks.faults import fault_point
from tasks.scene import load_centroid
from tasks.stage import Node, Stage, StageContext, drop, node
from tasks.tracking import log_dataset, mlflow_run

T = TypeVar("T")

VERIFIED_STAMP = "dataset.zarr.verified.json"  # beside dataset.zarr in the dataset stage's folder

# Every training stage of a process fits on this one thread. torch's OpenMP runtime (libgomp) keeps a team of
# worker threads for each thread that ever ran a parallel region, and once its teams hold more threads than the
# machine has cores it stops spinning between regions: each conv, matmul and Adam step then waits for sleeping
# workers to wake. Fitted on whichever Prefect pool thread ran the stage, the standard preset's command stages
# trained at 1,379 samples/s against 3,000-4,600 in a fresh process (2-core Intel box); one thread keeps one team.
# A daemon thread: a run interrupted mid-epoch exits without waiting for the epoch (an executor's thread is joined
# at exit).
_JOBS: queue.SimpleQueue = queue.SimpleQueue()
_TRAINER: threading.Thread | None = None
_TRAINER_LOCK = threading.Lock()


def _serve() -> None:
    while True:
        fn, args, kwargs, fut = _JOBS.get()
        if fut.set_running_or_notify_cancel():
            try:
                fut.set_result(fn(*args, **kwargs))
            except BaseException as e:  # handed to the stage thread, which raises it
                fut.set_exception(e)


def _on_trainer(fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """fn(*args, **kwargs) on the training thread (training stages queue for it); its exceptions propagate."""
    global _TRAINER
    with _TRAINER_LOCK:
        if _TRAINER is None or not _TRAINER.is_alive():
            _TRAINER = threading.Thread(target=_serve, name="singer-train", daemon=True)
            _TRAINER.start()
    fut: concurrent.futures.Future = concurrent.futures.Future()
    _JOBS.put((fn, args, kwargs, fut))
    return fut.result()


def _verified(ctx: StageContext, n: Node) -> VerifyReport:
    """The dataset's verification (its path and content digest), after checking it: never train on a dataset that
    lost or changed bytes since it was written. The first stage to train on it runs the full pass and stamps the
    stage folder; the next ones (a round's history, command and state stages) skip it while no file changed size
    or mtime."""
    folder = ctx.input(n, "dataset")
    report = verify_dataset(folder / "dataset.zarr", stamp=folder / VERIFIED_STAMP)
    if not report.ok:
        raise DatasetError(f"refusing to train: {report.line()}; run `singer verify` for the full list, delete "
                           f"{folder} and rerun `singer generate` to rebuild it")
    return report


def _train_body(ctx: StageContext, n: Node, tmp: Path) -> dict:
    import mlflow

    from singer_core.policy.train import train as fit

    stage, train = n.name, n.inputs["train"]
    report = _verified(ctx, n)
    ds_path = report.path
    tags = {"stage": stage, "key": n.key, "dataset_key": n.upstream["dataset"]}
    if "round" in n.inputs:  # a DAgger round (tasks.dagger): its runs say which
        tags["dagger_round"] = str(n.inputs["round"])
    with mlflow_run(stage, ctx.resolved, tags) as run:
        log_dataset(ds_path, report.content_digest, n.upstream["dataset"])  # lineage: the Dataset column

        run_id = run.info.run_id

        def on_epoch(st: str, epoch: int, metrics: dict) -> None:  # on the training thread: the run by its id
            mlflow.log_metrics({f"{st}/{k}": float(v) for k, v in metrics.items()
                                if isinstance(v, (int, float)) and k != "epoch"}, step=epoch, run_id=run_id)
            fault_point(f"{stage}.epoch")  # test hook (tasks/faults.py)

        if stage == TRAIN_HISTORY.name:
            init = ctx.input(n, "init") / "command.pt" if "init" in n.upstream else None  # DAgger: warm start
            result = _on_trainer(fit, ds_path, train, tmp, ctx.device, on_epoch=on_epoch, stages=("history",),
                                 init_checkpoint=init)
            best = result.best_val_loss["history"]
        else:
            result = _on_trainer(fit, ds_path, train, tmp, ctx.device, on_epoch=on_epoch, stages=("command",),
                                 history_checkpoint=ctx.input(n, "history") / "history.pt",
                                 probe_goals=_goals(ctx, n) if "targets" in n.inputs else None)
            best = result.best_val_loss["command"]
        mlflow.log_metrics({"best_val_loss": best, "train_samples": result.num_train_samples,
                            "val_samples": result.num_val_samples})
        for p in Path(tmp).glob("*.pt"):
            mlflow.log_artifact(str(p), artifact_path="checkpoints")
        (Path(tmp) / "history.json").write_text(json.dumps(result.history, indent=1))
        return {"best_val_loss": best, "mlflow_run_id": run.info.run_id, "samples_per_s": result.samples_per_s,
                "train_samples": result.num_train_samples, "val_samples": result.num_val_samples}


def _goals(ctx: StageContext, n: Node) -> dict[tuple[str, str], list[float]]:
    """Each training target's located centroid, by (scene name, query) as the dataset's manifest names them."""
    return {(scene, query): load_centroid(ctx.input(n, centroid_role(i)))[0].tolist()
            for i, (scene, query) in enumerate(n.inputs["targets"])}


# train fields that join a training stage's key only when set: at these values a store made before they existed
# stays fresh
_OFF_UNLESS_SET = {"lr_schedule": "constant", "ema_decay": 0.0}


def _train_slice(train: TrainParams, *without: str) -> dict:
    """train as a stage's key reads it: without `without`, and without the fields of _OFF_UNLESS_SET left off."""
    return drop(train, *without, *(k for k, off in _OFF_UNLESS_SET.items() if getattr(train, k) == off))


def _without_probe(inputs: dict) -> dict:
    """A stage's key slice without train.aux_goal_weight: stages it does not change keep their keys."""
    return {**inputs, "train": _train_slice(inputs["train"], "aux_goal_weight")}


def _command_slice(inputs: dict) -> dict:
    """The command stage's key: train.aux_goal_weight only when the probe runs (0 keeps the keys it had before)."""
    if inputs["train"].aux_goal_weight > 0:
        return {**inputs, "train": _train_slice(inputs["train"])}
    return _without_probe(inputs)


TRAIN_HISTORY = Stage("train_history", "train history encoder", "1", "training", "train",
                      {"dataset": "dataset", "init": "train_command"}, _train_body, _without_probe)
# init (DAgger round k only): round k-1's command checkpoint, every weight and the normalisation warm-started from it;
# the command stage then starts from this stage's checkpoint as always, so it is warm too
TRAIN_COMMAND = Stage("train_command", "train command policy", "1", "training",
                      "train (with aux_goal_weight > 0 the training targets' scene and query names)",
                      {"dataset": "dataset", "history": "train_history", "centroid:*": "centroid"}, _train_body,
                      _command_slice)
# centroid:i (only with train.aux_goal_weight > 0): the training targets' centroids, the goal probe's targets


def train_history_node(dataset: Node, train: TrainParams) -> Node:
    return node(TRAIN_HISTORY, {"train": train}, "history encoder", dataset=dataset)


def train_command_node(dataset: Node, history: Node, train: TrainParams,
                       targets: list[tuple[str, str, Node]] = ()) -> Node:
    """targets: (scene name, query, centroid node) of every training target, read only by the goal probe
    (train.aux_goal_weight > 0)."""
    inputs, ups = _probe_inputs({"train": train}, targets)
    return node(TRAIN_COMMAND, inputs, "command policy", dataset=dataset, history=history, **ups)


def _probe_inputs(inputs: dict, targets: list[tuple[str, str, Node]]) -> tuple[dict, dict[str, Node]]:
    """`inputs` and the upstream centroids with the targets' names when the goal probe runs, else unchanged."""
    if inputs["train"].aux_goal_weight <= 0:
        return inputs, {}
    return ({**inputs, "targets": [[s, q] for s, q, _ in targets]},
            {centroid_role(i): c for i, (_, _, c) in enumerate(targets)})


def dagger_learning_nodes(k: int, dataset: Node, previous: Node, train: TrainParams, epochs_history: int,
                          epochs_command: int, targets: list[tuple[str, str, Node]] = ()) -> list[Node]:
    """DAgger round k's [history, command, ONNX export] on its aggregated dataset, warm-started from `previous`
    (round k-1's command node; the behaviour-cloned one for k = 1) with the round's epochs; targets as for
    `train_command_node`."""
    warm = dataclasses.replace(train, epochs_history=epochs_history, epochs_command=epochs_command)
    inputs = {"train": warm, "round": k}
    history = node(TRAIN_HISTORY, inputs, f"history encoder (DAgger round {k})", dataset=dataset, init=previous)
    probe_inputs, ups = _probe_inputs(inputs, targets)
    command = node(TRAIN_COMMAND, probe_inputs, f"command policy (DAgger round {k})", dataset=dataset,
                   history=history, **ups)
    return [history, command, node(ONNX, {}, f"ONNX export (DAgger round {k})", command=command)]


# --- ONNX export ---------------------------------------------------------------------------------
def _onnx_body(ctx: StageContext, n: Node, tmp: Path) -> dict:
    """Export the trained policy to ONNX, check parity with PyTorch, log it to MLflow as a model."""
    import mlflow
    import onnx

    from singer_core.policy.export import export_onnx, onnx_parity_and_latency
    from singer_core.policy.svnet import load_checkpoint

    model, _ = load_checkpoint(ctx.input(n, "command") / "command.pt")
    model.eval()
    path = export_onnx(model, Path(tmp) / "policy.onnx")
    rep = onnx_parity_and_latency(model, path, batch=4, iters=50, warmup=5, seed=0, threads=1, tol=1e-4)
    summary = {k: v for k, v in dataclasses.asdict(rep).items() if isinstance(v, (int, float, bool, str))}
    run_id = ctx.store.record(n.stage.upstream_stage("command"), n.upstream["command"])["summary"].get("mlflow_run_id")
    if run_id:
        with mlflow.start_run(run_id=run_id):
            mlflow.log_artifact(str(path), artifact_path="onnx")
            mlflow.log_metrics({f"onnx/{k}": float(v) for k, v in summary.items()
                                if isinstance(v, (int, float)) and not isinstance(v, bool)})
            info = mlflow.onnx.log_model(onnx.load(str(path)), name="policy")
            summary["model_uri"] = info.model_uri
    return summary


ONNX = Stage("onnx", "ONNX export", "1", "training", "nothing (the trained policy only)", {"command": "train_command"},
             _onnx_body)


def onnx_node(command: Node) -> Node:
    return node(ONNX, {}, "ONNX export", command=command)


# --- the state-input command policy (the policy_state rung) -------------------------------------
def centroid_role(i: int) -> str:
    return f"centroid:{i}"


def _state_train_body(ctx: StageContext, n: Node, tmp: Path) -> dict:
    """Stage 2 of the state variant from the vision chain's history encoder; goals: each training target's located
    centroid, by (scene name, query) as the dataset's manifest names them."""
    from singer_core.policy.train import train as fit

    report = _verified(ctx, n)
    goals = _goals(ctx, n)
    result = _on_trainer(fit, report.path, n.inputs["train"], tmp, ctx.device, stages=("command",),
                         history_checkpoint=ctx.input(n, "history") / "history.pt", goals=goals)
    (Path(tmp) / "history.json").write_text(json.dumps(result.history, indent=1))
    return {"best_val_loss": result.best_val_loss["command"], "samples_per_s": result.samples_per_s,
            "train_samples": result.num_train_samples, "val_samples": result.num_val_samples,
            "goals": {f"{s} / {q}": [round(v, 4) for v in c] for (s, q), c in goals.items()}}


TRAIN_COMMAND_STATE = Stage("train_command_state", "train state command policy", "1", "training",
                            "train, the training targets' scene and query names",
                            {"dataset": "dataset", "history": "train_history", "centroid:*": "centroid"},
                            _state_train_body, _without_probe)
ONNX_STATE = Stage("onnx_state", "state policy ONNX export", "1", "training", "nothing (the trained policy only)",
                   {"command": "train_command_state"}, _onnx_body)


def state_chain_nodes(dataset: Node, history: Node, targets: list[tuple[str, str, Node]],
                      train: TrainParams) -> list[Node]:
    """[state command policy, its ONNX export]; targets: (scene name, query, centroid node) of every training
    target, in the plan's order."""
    ups = {centroid_role(i): c for i, (_, _, c) in enumerate(targets)}
    command = node(TRAIN_COMMAND_STATE, {"train": train, "targets": [[s, q] for s, q, _ in targets]},
                   "state command policy", dataset=dataset, history=history, **ups)
    return [command, node(ONNX_STATE, {}, "state policy ONNX export", command=command)]
