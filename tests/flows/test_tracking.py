"""MLflow layout (tasks.tracking) on a real sqlite store, without a pipeline: stage runs nest under the parent that
announced their key whichever process or thread runs them, a sweep's parents nest under one sweep run, the parent
names what it reused and carries its children's results and dataset; evaluation metrics share one naming scheme.
Names of flow runs come from the preset and the overrides (flows.pipeline.run_label)."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from singer_core.data import verify_dataset
from tests.data.test_zarr_dataset import build

ROOT = Path(__file__).resolve().parents[2]
SUMMARY = {"easy": {c: {"n": 2, "outcomes": {"goal": {"k": k, "n": 2, "rate": k / 2}, "collision": {"k": 0, "n": 2, "rate": 0.0}},
                        "flags": {"collision": {"k": 1, "n": 2, "rate": 0.5}}, "time_to_goal_median_s": None,
                        "time_to_goal_n": 0, "final_distance_median_m": 3.25}
                    for c, k in (("policy", 1), ("baseline", 0))}}
# A stage run in another process (a Dask worker): only the config and the node's stage and key reach it.
CHILD = """
import json, sys
import mlflow
from tasks.tracking import log_dataset, mlflow_run
resolved, stage, key, ds, digest = json.loads(sys.argv[1])
with mlflow_run(stage, resolved, {"stage": stage, "key": key}) as run:
    log_dataset(ds, digest, "dskey")
    mlflow.log_metric("best_val_loss", 0.7)
print(run.info.run_id)
"""


@pytest.fixture
def store(tmp_path, monkeypatch):
    """A config whose MLflow store is sqlite under its own artifacts root (as in a fresh shell)."""
    for k in ("MLFLOW_TRACKING_URI", "SINGER_MLFLOW_ARTIFACTS", "SINGER_MLFLOW_EXPERIMENT"):
        monkeypatch.delenv(k, raising=False)
    import mlflow

    resolved = {"paths": {"artifacts": str(tmp_path)}, "tracking": {"uri": "", "experiment": "t"}, "train": {"lr": 0.001}}
    return resolved, mlflow.MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")


def test_stage_runs_nest_under_their_parent_from_any_process_and_a_sweep_groups_parents(store, tmp_path):
    import mlflow

    from tasks import tracking

    resolved, client = store
    ds = build(tmp_path / "data")
    digest = verify_dataset(ds).content_digest

    def child(stage: str, key: str) -> str:
        args = json.dumps([resolved, stage, key, str(ds), digest])
        out = subprocess.run([sys.executable, "-c", CHILD, args], cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr
        return out.stdout.split()[-1]

    old = child("train_history", "k1")  # no running parent announced k1: a top-level run, later reused
    sweep = {"id": "s1", "name": "smoke · train.lr=1e-3,3e-4", "overrides": "experiment=smoke train.lr=1e-3,3e-4"}
    report = tmp_path / "report.md"
    report.write_text("# report\n")
    with tracking.pipeline_run("smoke · train.lr=1e-3", resolved, {"train_command": "k2", "evaluate": "k3"},
                               {"train_history": old}, {"singer.flow": "pipeline"}, sweep) as parent:
        command = child("train_command", "k2")
        found: list[str] = []  # the report on another thread, as on Prefect's thread pool
        t = threading.Thread(target=lambda: found.append(tracking.log_evaluation(
            SUMMARY, {"markdown": [str(report)]}, resolved, {"stage": "evaluate", "key": "k3"})))
        t.start()
        t.join()
        tracking.adopt(parent, resolved, {"train_history": old, "train_command": command, "evaluate": found[0]})
    with pytest.raises(RuntimeError), tracking.pipeline_run("smoke · train.lr=3e-4", resolved, {"train_history": "k4"},
                                                            {}, {"singer.flow": "pipeline"}, sweep) as failed:
        raise RuntimeError("a stage failed")

    runs = {r.info.run_id: r for r in client.search_runs([client.get_experiment_by_name("t").experiment_id])}
    parent_of = {i: r.data.tags.get("mlflow.parentRunId") for i, r in runs.items()}
    assert parent_of[command] == parent_of[found[0]] == parent and parent_of[old] is None
    sweep_id = parent_of[parent]
    assert parent_of[failed] == sweep_id and runs[sweep_id].info.run_name == "sweep · " + sweep["name"]
    assert {i for i, p in parent_of.items() if p == sweep_id} == {parent, failed}
    assert runs[parent].info.status == "FINISHED" and runs[failed].info.status == "FAILED"
    assert runs[sweep_id].info.status == "FAILED"  # its last member's outcome

    p = runs[parent].data
    assert p.tags["singer.kind"] == "pipeline" and p.tags["singer.key.train_command"] == "k2"
    assert p.tags["singer.reused.train_history"] == old and "reused: train_history" in p.tags["mlflow.note.content"]
    assert p.params["train.lr"] == "0.001" and p.params["dataset_digest"] == digest
    assert p.metrics["train_history/best_val_loss"] == p.metrics["train_command/best_val_loss"] == 0.7
    assert p.metrics["easy/policy/outcome.goal"] == 0.5
    # Both training runs and the parent show the same dataset: one name, one digest, the profile from its attributes.
    inputs = [runs[i].inputs.dataset_inputs for i in (old, command, parent)]
    assert {(d[0].dataset.name, d[0].dataset.digest) for d in inputs} == {("dataset-dskey", digest)}
    profile = json.loads(inputs[0][0].dataset.profile)
    assert profile["scenes"] == ["office", "warehouse"] and profile["samples"] == verify_dataset(ds).samples

    ev = runs[found[0]].data.metrics
    assert ev["easy/policy/outcome.goal"] == 0.5 and ev["easy/policy/flag.collision"] == 0.5
    assert ev["easy/baseline/final_distance_median_m"] == 3.25 and "easy/policy/time_to_goal_median_s" not in ev
    table = json.loads(Path(mlflow.artifacts.download_artifacts(run_id=found[0], artifact_path="evaluation/table.json",
                                                               tracking_uri=client.tracking_uri)).read_text())
    assert table["columns"][:3] == ["split", "controller", "outcome.goal"]
    assert [row[:2] for row in table["data"]] == [["easy", "policy"], ["easy", "baseline"]]
    assert "time_to_goal_median_s" in table["columns"]  # a column for every run, empty where no trial reached the goal


def test_run_names_say_which_preset_and_overrides_ran():
    from flows.pipeline import default_preset, run_label

    assert run_label(["experiment=smoke", "train.lr=3e-4", "paths.artifacts=/tmp/a"]) == "smoke · train.lr=3e-4"
    assert run_label(["paths.artifacts=/tmp/a", "tracking.experiment=x"]) == default_preset() == "quick"
    assert run_label(["train.lr=1e-3,3e-4", "+experiment=paper", "runner=dask"]) == "paper · train.lr=1e-3,3e-4 runner=dask"
