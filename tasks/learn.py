"""Learning stages: train history encoder -> train command policy -> ONNX export, each cached by key
and tracked as an MLflow run in the project's store (only when it actually computes)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from prefect import task

from singer_core.data import DatasetError, verify_dataset
from singer_core.policy.train import TrainParams
from tasks.faults import fault_point
from tasks.store import StageStore, stage_key

VERSIONS = {"train_history": "1", "train_command": "1", "onnx": "1"}
EXPERIMENT = "singer"  # default when neither the config's tracking.experiment nor SINGER_MLFLOW_EXPERIMENT names one


def flat_params(d: dict, prefix: str = "") -> dict[str, str]:
    """Nested config -> {"a.b.c": "value"} for mlflow.log_params (values cut to MLflow's 6000 chars)."""
    out: dict[str, str] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flat_params(v, key + "."))
        else:
            out[key] = json.dumps(v)[:6000] if not isinstance(v, str) else v[:6000]
    return out


def _mlflow_run(name: str, resolved: dict, tags: dict):
    """Start the MLflow run `name` (the stage) in the store and experiment of the run's own config.

    The config travels with the task, the environment of the process it lands in may not (a Dask worker
    on another machine, a run triggered on `singer serve`): experiment from `tracking.experiment`; store
    from `tracking.uri`, else the process's MLFLOW_TRACKING_URI, else sqlite under `paths.artifacts`.
    """
    import os

    import mlflow

    tracking, root = resolved.get("tracking") or {}, Path((resolved.get("paths") or {}).get("artifacts") or ".")
    if tracking.get("uri"):
        mlflow.set_tracking_uri(tracking["uri"])
    elif "MLFLOW_TRACKING_URI" not in os.environ:
        mlflow.set_tracking_uri(f"sqlite:///{root.resolve() / 'mlflow.db'}")
    experiment = tracking.get("experiment") or os.environ.get("SINGER_MLFLOW_EXPERIMENT", EXPERIMENT)
    if mlflow.get_experiment_by_name(experiment) is None:
        # Without an explicit location MLflow puts artifacts in ./mlruns of whatever the working directory is.
        artifacts = Path(os.environ.get("SINGER_MLFLOW_ARTIFACTS") or root / "mlruns")
        mlflow.create_experiment(experiment, artifact_location=artifacts.resolve().as_uri())
    mlflow.set_experiment(experiment)
    run = mlflow.start_run(run_name=name, tags=tags)
    params = flat_params(resolved)
    items = list(params.items())
    for i in range(0, len(items), 100):  # MLflow caps a batch at 100 params
        mlflow.log_params(dict(items[i:i + 100]))
    return run


def train_key(stage: str, dataset: str, train: TrainParams, upstream: dict | None = None) -> str:
    return stage_key(stage, VERSIONS[stage], {"train": train}, {"dataset": dataset, **(upstream or {})})


def run_train(store: StageStore, stage: str, dataset: str, train: TrainParams, device: str, resolved: dict,
              history: str | None = None) -> dict:
    """stage: train_history (stage 1) or train_command (stage 2, from the train_history output)."""
    import mlflow

    from singer_core.policy.train import train as fit

    up = {"history": history} if history else {}
    key = train_key(stage, dataset, train, up)
    if store.done(stage, key):
        return store.record(stage, key)
    ds_path = store.path("dataset", dataset) / "dataset.zarr"
    report = verify_dataset(ds_path)  # never train on a dataset that lost or changed bytes since it was written
    if not report.ok:
        raise DatasetError(f"refusing to train: {report.line()}; run `singer verify` for the full list, delete "
                           f"{store.path('dataset', dataset)} and rerun `singer generate` to rebuild it")

    def write(tmp: Path) -> dict:
        with _mlflow_run(stage, resolved, {"stage": stage, "key": key, "dataset_key": dataset}) as run:
            mlflow.log_param("dataset_digest", dataset)

            def on_epoch(st: str, epoch: int, metrics: dict) -> None:
                mlflow.log_metrics({f"{st}/{k}": float(v) for k, v in metrics.items()
                                    if isinstance(v, (int, float)) and k != "epoch"}, step=epoch)
                fault_point(f"{stage}.epoch")  # test hook (tasks/faults.py)

            if stage == "train_history":
                result = fit(ds_path, train, tmp, device, on_epoch=on_epoch, stages=("history",))
                best = result.best_val_loss["history"]
            else:
                hist = store.path("train_history", history) / "history.pt"
                result = fit(ds_path, train, tmp, device, on_epoch=on_epoch, stages=("command",),
                             history_checkpoint=hist)
                best = result.best_val_loss["command"]
            mlflow.log_metrics({"best_val_loss": best, "train_samples": result.num_train_samples,
                                "val_samples": result.num_val_samples})
            for p in Path(tmp).glob("*.pt"):
                mlflow.log_artifact(str(p), artifact_path="checkpoints")
            (Path(tmp) / "history.json").write_text(json.dumps(result.history, indent=1))
            return {"best_val_loss": best, "mlflow_run_id": run.info.run_id,
                    "samples_per_s": result.samples_per_s, "train_samples": result.num_train_samples,
                    "val_samples": result.num_val_samples}

    return store.publish(stage, key, write, {"train": train}, {"dataset": dataset, **up})


def onnx_key(command: str) -> str:
    return stage_key("onnx", VERSIONS["onnx"], {}, {"command": command})


def run_onnx(store: StageStore, command: str) -> dict:
    """Export the trained policy to ONNX, check parity with PyTorch, log it to MLflow as a model."""
    key = onnx_key(command)
    if store.done("onnx", key):
        return store.record("onnx", key)

    def write(tmp: Path) -> dict:
        import mlflow
        import onnx

        from singer_core.policy.export import export_onnx, onnx_parity_and_latency
        from singer_core.policy.svnet import load_checkpoint

        model, _ = load_checkpoint(store.path("train_command", command) / "command.pt")
        model.eval()
        path = export_onnx(model, Path(tmp) / "policy.onnx")
        rep = onnx_parity_and_latency(model, path, batch=4, iters=50, warmup=5, seed=0, threads=1, tol=1e-4)
        summary = {k: v for k, v in dataclasses.asdict(rep).items() if isinstance(v, (int, float, bool, str))}
        run_id = store.record("train_command", command)["summary"].get("mlflow_run_id")
        if run_id:
            with mlflow.start_run(run_id=run_id):
                mlflow.log_artifact(str(path), artifact_path="onnx")
                mlflow.log_metrics({f"onnx/{k}": float(v) for k, v in summary.items()
                                    if isinstance(v, (int, float)) and not isinstance(v, bool)})
                info = mlflow.onnx.log_model(onnx.load(str(path)), name="policy")
                summary["model_uri"] = info.model_uri
        return summary

    return store.publish("onnx", key, write, {}, {"command": command})


# --- Prefect tasks --------------------------------------------------------------------------------
def _gate(stage: str, key_of):
    def key_fn(_ctx, p: dict) -> str | None:
        key = key_of(p)
        return f"{stage}-{key}" if StageStore(p["artifacts"]).done(stage, key) else None

    return key_fn


@task(name="train history encoder", cache_key_fn=_gate("train_history", lambda p: train_key(
    "train_history", p["dataset"], p["train"])))
def train_history_task(artifacts: str, dataset: str, train: TrainParams, device: str, resolved: dict) -> dict:
    return run_train(StageStore(artifacts), "train_history", dataset, train, device, resolved)


@task(name="train command policy", cache_key_fn=_gate("train_command", lambda p: train_key(
    "train_command", p["dataset"], p["train"], {"history": p["history"]})))
def train_command_task(artifacts: str, dataset: str, train: TrainParams, device: str, resolved: dict,
                       history: str) -> dict:
    return run_train(StageStore(artifacts), "train_command", dataset, train, device, resolved, history)


@task(name="ONNX export", cache_key_fn=_gate("onnx", lambda p: onnx_key(p["command"])))
def onnx_task(artifacts: str, command: str) -> dict:
    return run_onnx(StageStore(artifacts), command)
