"""MLflow runs of the stages that track themselves (training, export, the evaluation report)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from tasks.store import flatten

EXPERIMENT = "singer"  # default when neither the config's tracking.experiment nor SINGER_MLFLOW_EXPERIMENT names one


def flat_params(resolved: dict) -> dict[str, str]:
    """Nested config -> {"a.b.c": "value"} for mlflow.log_params (values cut to MLflow's 6000 chars)."""
    return {k: (v if isinstance(v, str) else json.dumps(v))[:6000] for k, v in flatten(resolved).items()}


def mlflow_run(name: str, resolved: dict, tags: dict):
    """Start the MLflow run `name` (the stage) in the store and experiment of the run's own config.

    The config travels with the task, the environment of the process it lands in may not (a Dask worker
    on another machine, a run triggered on `singer serve`): experiment from `tracking.experiment`; store
    from `tracking.uri`, else the process's MLFLOW_TRACKING_URI, else sqlite under `paths.artifacts`.
    """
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
    items = list(flat_params(resolved).items())
    for i in range(0, len(items), 100):  # MLflow caps a batch at 100 params
        mlflow.log_params(dict(items[i:i + 100]))
    return run


def log_evaluation(summary: dict, files: dict[str, list[str]], resolved: dict, tags: dict) -> str:
    """The evaluation report as the MLflow run `evaluate`: one metric per split, controller and outcome or flag
    (`<split>/<controller>/<metric>`, the rate), the report's files as artifacts. Returns the run id.

    summary: `singer_core.evaluation.summarize(trials)`; files: `write_report`'s groups of written paths."""
    import mlflow

    with mlflow_run("evaluate", resolved, tags) as run:
        for split, per in summary.items():
            for ctrl, m in per.items():
                for group in ("outcomes", "flags"):
                    for metric, v in m.get(group, {}).items():
                        if isinstance(v, dict) and "rate" in v:
                            mlflow.log_metric(f"{split}/{ctrl}/{metric}", float(v["rate"]))
        for group in files.values():
            for f in group:
                mlflow.log_artifact(f, artifact_path="report")
        return run.info.run_id
