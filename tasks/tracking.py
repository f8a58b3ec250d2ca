"""MLflow runs, laid out for browsing: one parent run per flow run that computes a tracked stage, the stage runs
(training, export, the evaluation report) nested under it, and the parents of one `-m` sweep under a sweep run.

    sweep · smoke · train.lr=1e-3,3e-4                      singer.kind=sweep (only for -m)
      smoke · train.lr=1e-3                                 singer.kind=pipeline: the config as params, the git
        train_history, train_command, evaluate              revision, the stage keys, the reused runs, the dataset
                                                            and the children's final metrics
                                                            singer.kind=stage

A stage run finds its parent through the tracking store, not through the process that runs it: the parent announces
the key of every tracked stage it is about to compute (tag `singer.key.<stage>`), and a stage run nests under the
newest running parent that announced its key. Only the config and the node travel with a task, so this holds on
Prefect's thread pool, inline, and in a Dask worker on another machine that shares the store. A cached stage computes
nothing and keeps its old run; the parent names it (`singer.reused.<stage>`).
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tasks.store import flatten

EXPERIMENT = "singer"  # default when neither the config's tracking.experiment nor SINGER_MLFLOW_EXPERIMENT names one
TRACKED = ("train_history", "train_command", "evaluate")  # the stages whose bodies open an MLflow run
KIND = "singer.kind"  # sweep | pipeline | stage


def flat_params(resolved: dict) -> dict[str, str]:
    """Nested config -> {"a.b.c": "value"} for mlflow.log_params (values cut to MLflow's 6000 chars)."""
    return {k: (v if isinstance(v, str) else json.dumps(v))[:6000] for k, v in flatten(resolved).items()}


# --- the store and experiment of a run's own config ------------------------------------------------
def store_uri(resolved: dict) -> str:
    """`tracking.uri`, else the process's MLFLOW_TRACKING_URI, else sqlite under `paths.artifacts`.

    The config travels with the task, the environment of the process it lands in may not (a Dask worker on another
    machine, a run triggered on `singer serve`)."""
    tracking, root = resolved.get("tracking") or {}, Path((resolved.get("paths") or {}).get("artifacts") or ".")
    return tracking.get("uri") or os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{root.resolve() / 'mlflow.db'}"


def experiment_id(client, resolved: dict) -> str:
    """The id of the config's experiment (`tracking.experiment`), created with its artifacts under the artifacts root."""
    from mlflow.exceptions import MlflowException

    name = (resolved.get("tracking") or {}).get("experiment") or os.environ.get("SINGER_MLFLOW_EXPERIMENT", EXPERIMENT)
    if (exp := client.get_experiment_by_name(name)) is not None:
        return exp.experiment_id
    # Without an explicit location MLflow puts artifacts in ./mlruns of whatever the working directory is.
    root = Path((resolved.get("paths") or {}).get("artifacts") or ".")
    artifacts = Path(os.environ.get("SINGER_MLFLOW_ARTIFACTS") or root / "mlruns")
    try:
        return client.create_experiment(name, artifact_location=artifacts.resolve().as_uri())
    except MlflowException:  # created meanwhile by another process of the same run
        return client.get_experiment_by_name(name).experiment_id


def _log_params(client, run_id: str, resolved: dict) -> None:
    from mlflow.entities import Param

    items = [Param(k, v) for k, v in flat_params(resolved).items()]
    for i in range(0, len(items), 100):  # MLflow caps a batch at 100 params
        client.log_batch(run_id, params=items[i:i + 100])


@functools.lru_cache(maxsize=1)
def git_tags() -> dict[str, str]:
    """The project checkout's revision as MLflow's own tag (shown as the run's git commit), and whether tracked files
    differ from it; nothing when the project is not a git checkout (an installed wheel)."""
    repo = Path(__file__).resolve().parents[1]
    try:
        rev = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return {}
    if rev.returncode != 0:
        return {}
    return {"mlflow.source.git.commit": rev.stdout.strip(), "singer.git_dirty": str(bool(dirty.stdout.strip())).lower()}


# --- stage runs ------------------------------------------------------------------------------------
def parent_of(client, exp_id: str, stage: str | None, key: str | None) -> str | None:
    """The newest running parent run that announced it computes `stage` at `key` (None outside a tracked flow)."""
    if not stage or not key:
        return None
    runs = client.search_runs([exp_id], filter_string=f"tags.`singer.key.{stage}` = '{key}' and "
                              f"tags.`{KIND}` = 'pipeline' and attributes.status = 'RUNNING'",
                              order_by=["attributes.start_time DESC"], max_results=1)
    return runs[0].info.run_id if runs else None


def mlflow_run(name: str, resolved: dict, tags: dict):
    """Start the MLflow run `name` (the stage) in the store and experiment of the run's own config, nested under the
    parent that announced `tags["stage"]` at `tags["key"]`, with the flattened config as params."""
    import mlflow

    uri = store_uri(resolved)
    mlflow.set_tracking_uri(uri)
    client = mlflow.MlflowClient(uri)
    exp = experiment_id(client, resolved)
    mlflow.set_experiment(experiment_id=exp)
    parent = parent_of(client, exp, tags.get("stage"), tags.get("key"))
    run = mlflow.start_run(run_name=name, parent_run_id=parent, tags={KIND: "stage", **git_tags(), **tags})
    _log_params(client, run.info.run_id, resolved)
    return run


def log_dataset(path: str | os.PathLike, digest: str, key: str) -> None:
    """The dataset as the active run's training input: its content digest (what `singer verify` prints), its folder,
    and a profile of counts, scenes, queries and arrays from its attributes. Two runs on the same data show the same
    dataset (MLflow keeps one per name and digest); name `dataset-<key>` is its folder in the stage store."""
    import mlflow
    from mlflow.data.meta_dataset import MetaDataset
    from mlflow.data.sources import LocalArtifactDatasetSource

    from singer_core.data import SingerDataset

    ds = SingerDataset.open(path)
    profile = {"samples": ds.num_samples, "windows": ds.num_windows, "window_steps": ds.window_steps,
               "scenes": sorted(set(ds.scenes.values())), "queries": sorted(set(ds.queries.values())),
               "arrays": {k: f"{a.dtype}{list(a.shape)}" for k, a in ds.arrays.items()}}

    class ProfiledDataset(MetaDataset):  # MetaDataset has no profile; MLflow shows a dataset's profile beside it
        @property
        def profile(self) -> dict:
            return profile

        def to_dict(self) -> dict[str, str]:
            return {**super().to_dict(), "profile": json.dumps(profile)}

    source = LocalArtifactDatasetSource(str(Path(path).resolve()))
    mlflow.log_input(ProfiledDataset(source, name=f"dataset-{key}", digest=digest), context="training",
                     tags={"singer.dataset_key": key})
    mlflow.log_params({"dataset_digest": digest, "dataset_key": key, "dataset_samples": ds.num_samples,
                       "dataset_windows": ds.num_windows})


# --- the evaluation report -------------------------------------------------------------------------
def _group_row(m: Mapping) -> dict[str, Any]:
    """One (split, controller) group of `summarize` as flat columns: `outcome.<name>` and `flag.<name>` rates (an
    outcome and a flag may share a name: collision), then every scalar (n, medians; None where no trial had one)."""
    row: dict[str, Any] = {}
    for group, prefix in (("outcomes", "outcome"), ("flags", "flag")):
        for metric, v in m.get(group, {}).items():
            if isinstance(v, dict) and "rate" in v:
                row[f"{prefix}.{metric}"] = float(v["rate"])
    row |= {k: v for k, v in m.items() if v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))}
    return row


def evaluation_metrics(summary: Mapping) -> dict[str, float]:
    """`<split>/<controller>/<metric>` for every split and controller of `summarize(trials)`, `<metric>` a column
    of `_group_row` that has a value (one naming scheme across runs, so MLflow lines them up)."""
    return {f"{split}/{ctrl}/{k}": float(v) for split, per in summary.items() for ctrl, m in per.items()
            for k, v in _group_row(m).items() if v is not None}


def evaluation_table(summary: Mapping) -> dict[str, list]:
    """One row per split and controller, the columns named as the metrics (for MLflow's table view)."""
    rows = [{"split": split, "controller": ctrl, **_group_row(m)} for split, per in summary.items() for ctrl, m in per.items()]
    columns = list(dict.fromkeys(c for r in rows for c in r))
    return {c: [r.get(c) for r in rows] for c in columns}


def log_evaluation(summary: dict, files: dict[str, list[str]], resolved: dict, tags: dict) -> str:
    """The evaluation report as the MLflow run `evaluate`: the metrics of `evaluation_metrics`, the per-split,
    per-controller table (`evaluation/table.json`, sortable in MLflow's evaluation view) and the report's files
    (JSON, markdown, bar chart, trajectory plots, video) as artifacts under `report/`. Returns the run id.

    summary: `singer_core.evaluation.summarize(trials)`; files: `write_report`'s groups of written paths."""
    import mlflow

    with mlflow_run("evaluate", resolved, tags) as run:
        mlflow.log_metrics(evaluation_metrics(summary))
        mlflow.log_table(evaluation_table(summary), artifact_file="evaluation/table.json")
        for group in files.values():
            for f in group:
                mlflow.log_artifact(f, artifact_path="report")
        return run.info.run_id


# --- parents ---------------------------------------------------------------------------------------
def _sweep_run(client, exp_id: str, sweep: Mapping[str, str]) -> str:
    """The sweep's run (found by `singer.sweep_id`, created by its first member), running again while a member runs."""
    runs = client.search_runs([exp_id], filter_string=f"tags.`singer.sweep_id` = '{sweep['id']}' and tags.`{KIND}` = 'sweep'",
                              max_results=1)
    if runs:
        client.update_run(runs[0].info.run_id, status="RUNNING")
        return runs[0].info.run_id
    tags = {KIND: "sweep", "singer.sweep_id": sweep["id"], "singer.overrides": sweep.get("overrides", ""), **git_tags()}
    return client.create_run(exp_id, run_name=f"sweep · {sweep['name']}", tags=tags).info.run_id


@contextmanager
def pipeline_run(name: str, resolved: dict, keys: Mapping[str, str], reused: Mapping[str, str], tags: Mapping[str, str],
                 sweep: Mapping[str, str] | None = None) -> Iterator[str]:
    """The parent MLflow run of one flow run, for as long as the block lasts (FINISHED, or FAILED / KILLED if it raises).

    keys: stage -> key of each tracked stage the flow computes (announced, so that their runs nest here);
    reused: stage -> MLflow run id of each tracked stage it found cached; tags: the flow's own (flow, preset,
    overrides, Prefect flow run); sweep: {"id", "name", "overrides"} of the `-m` sweep it belongs to, if any.
    Yields the run id; `adopt` copies the stage runs' results onto it at the end.
    """
    import mlflow

    client = mlflow.MlflowClient(store_uri(resolved))
    exp = experiment_id(client, resolved)
    sweep_id = _sweep_run(client, exp, sweep) if sweep else None
    note = [f"**{name}** ({tags.get('singer.flow', 'flow')})", "",
            "computed: " + (", ".join(f"{s} (`{k}`)" for s, k in keys.items()) or "nothing"),
            "reused: " + (", ".join(f"{s} (run `{r}`)" for s, r in reused.items()) or "nothing")]
    all_tags = {KIND: "pipeline", **git_tags(), **tags, **{f"singer.key.{s}": k for s, k in keys.items()},
                **{f"singer.reused.{s}": r for s, r in reused.items()}, "mlflow.note.content": "\n".join(note)}
    if reused:
        all_tags["singer.reused"] = ",".join(reused.values())
    if sweep_id:
        all_tags |= {"mlflow.parentRunId": sweep_id, "singer.sweep": sweep["name"]}
    run_id = client.create_run(exp, run_name=name, tags=all_tags).info.run_id
    _log_params(client, run_id, resolved)
    status = "FAILED"
    try:
        yield run_id
        status = "FINISHED"
    except KeyboardInterrupt:
        status = "KILLED"
        raise
    finally:
        client.set_terminated(run_id, status)
        if sweep_id:
            client.set_terminated(sweep_id, status)


def adopt(parent_id: str, resolved: dict, runs: Mapping[str, str]) -> None:
    """Copy onto the parent what its stage runs (computed now or reused) found, so that comparing parents compares
    pipelines: each run's latest metrics (a name without a `/` gets its stage as prefix), the training dataset as its
    input and the dataset's params (`dataset_digest`, ...).

    runs: stage -> MLflow run id."""
    import mlflow
    from mlflow.entities import Metric, Param

    client = mlflow.MlflowClient(store_uri(resolved))
    metrics: dict[str, float] = {}
    datasets: dict[tuple[str, str], Any] = {}
    params: dict[str, str] = {}
    for stage, run_id in runs.items():
        run = client.get_run(run_id)
        metrics |= {k if "/" in k else f"{stage}/{k}": v for k, v in run.data.metrics.items()}
        for d in run.inputs.dataset_inputs:
            datasets[(d.dataset.name, d.dataset.digest)] = d
            params |= {k: v for k, v in run.data.params.items() if k.startswith("dataset_")}
    stamp = client.get_run(parent_id).info.start_time
    items = [Metric(k, float(v), stamp, 0) for k, v in metrics.items()]
    for i in range(0, len(items), 1000):  # MLflow caps a batch at 1000 metrics
        client.log_batch(parent_id, metrics=items[i:i + 1000])
    if datasets:
        client.log_inputs(parent_id, datasets=list(datasets.values()))
        client.log_batch(parent_id, params=[Param(k, v) for k, v in params.items()])
