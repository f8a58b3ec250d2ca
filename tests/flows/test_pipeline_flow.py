"""The whole pipeline on the smoke preset: a training-only change re-runs training, export and evaluation only;
adding an evaluation split flies only that split (and the report)."""

from __future__ import annotations

import pytest

SMOKE = ["experiment=smoke"]


@pytest.fixture(scope="module")
def pipeline(smoke_pipeline):
    from flows.pipeline import pipeline_flow

    art, first = smoke_pipeline  # the session's first smoke pipeline (tests/conftest.py), shared with test_faults
    return pipeline_flow, art, first


def test_training_change_reruns_only_training_export_and_evaluation(pipeline):
    flow, art, first = pipeline
    ov = SMOKE + [f"paths.artifacts={art}"]
    assert not any(d["cached"] for d in first["learn"].values()) and not first["evaluate"]["cached"]
    assert first["learn"]["onnx"]["max_abs_diff"] <= 1e-4
    assert first["evaluate"]["trials"] == 8  # 2 trials x (expert, policy_state, policy, baseline)

    changed = flow(ov + ["train.lr=3e-4"])
    assert all(d["computed"] == 0 for d in changed["stages"].values())  # no generation stage re-ran
    assert not any(d["cached"] for d in changed["learn"].values()) and not changed["evaluate"]["cached"]
    assert changed["learn"]["train_command"]["key"] != first["learn"]["train_command"]["key"]

    import os

    import mlflow

    mlflow.set_tracking_uri(os.environ["MLFLOW_TRACKING_URI"])  # the smoke store (conftest), whatever ran in between
    runs = mlflow.search_runs(experiment_names=["singer"])
    stage_runs = runs[runs["tags.stage"].isin(["train_history", "train_command", "evaluate"])]
    assert len(stage_runs) == 6  # 2 x (train_history, train_command, evaluate), beside their pipelines' parent runs
    assert set(stage_runs["params.train.lr"]) == {"0.0001", "0.0003"}

    assert first["evaluate"]["splits"].keys() == {"easy"} and not changed["evaluate"]["splits"]["easy"]["cached"]
    two = "eval.splits=[{name: easy, targets: [{scene: office, query: office chair}]}, " \
          "{name: medium, targets: [{scene: office, query: potted plant}]}]"
    more = flow(ov + ["train.lr=3e-4", two])
    assert all(d["computed"] == 0 for d in more["stages"].values()) and all(d["cached"] for d in more["learn"].values())
    assert more["evaluate"]["splits"]["easy"] == changed["evaluate"]["splits"]["easy"] | {"cached": True}
    assert not more["evaluate"]["splits"]["medium"]["cached"] and not more["evaluate"]["cached"]
    assert more["evaluate"]["trials"] == 16 and "| medium | policy |" in more["evaluate"]["table"]
