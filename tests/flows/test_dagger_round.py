"""One DAgger round run as stages on the smoke preset's trained policy: the flights' windows carry finite expert labels
inside the drone's bounds, go through shard + dataset as source 1 beside the expert data, and round 1 trains warm
from the behaviour-cloned checkpoint."""

from __future__ import annotations

import os
import shutil

import mlflow
import numpy as np
import pytest
import torch


@pytest.fixture(scope="module")
def round1(smoke_pipeline, tmp_path_factory):
    """Round 1 (β = 1: the flights last a window even under the smoke policy) on a copy of the session's smoke store."""
    from flows.config import load_config
    from flows.plan import make_plan
    from tasks.stage import StageContext, run_stage

    ref_art, _ = smoke_pipeline
    art = tmp_path_factory.mktemp("dagger")
    shutil.copytree(ref_art / "cache", art / "cache")
    cfg = load_config(["experiment=smoke", f"paths.artifacts={art}", "dagger.rounds=1", "dagger.starts=2",
                       "dagger.held_out=1", "dagger.batch_size=2", "dagger.beta=[1.0]", "dagger.epochs_command=1"])
    plan = make_plan(cfg)
    # its own MLflow store: the session's smoke store counts its pipelines' stage runs (test_pipeline_flow)
    ctx = StageContext(str(art), threads=1, resolved={"paths": {"artifacts": str(art)},
                                                      "tracking": {"uri": f"sqlite:///{art / 'mlflow.db'}"}})
    torch.set_num_threads(1)
    saved = os.environ.get("MLFLOW_TRACKING_URI")  # the session's smoke store: later tests count its runs
    try:
        records = {(n.name, n.key): run_stage(n, ctx) for n in plan.dagger_nodes()}
    finally:
        if saved is not None:
            os.environ["MLFLOW_TRACKING_URI"] = saved
            mlflow.set_tracking_uri(saved)
    return cfg, plan, ctx, records


def test_flights_are_relabelled_into_finite_windows_within_the_drones_bounds(round1):
    from tasks.rollouts import load_rollouts

    cfg, plan, ctx, records = round1
    (fly,) = plan.dagger[0].fly
    summary = records[(fly.name, fly.key)]["summary"]
    ro = load_rollouts(ctx.store.path(fly.name, fly.key))
    r, t = ro["states"].shape[:2]
    assert r == summary["windows"] > 0 and t == cfg.dataset.steps and summary["labels"] == r * t
    assert summary["flights"] == 2 and summary["held_out_flights"] == 1 and 0.0 <= summary["held_out_goal_rate"] <= 1.0
    a = ro["actions"]
    assert np.isfinite(a).all() and np.isfinite(ro["states"]).all()
    assert (a >= cfg.drone.u_min - 1e-6).all() and (a <= cfg.drone.u_max + 1e-6).all()
    assert (a[..., 0] > 0.05).all()  # thrust: the expert holds the drone up, never the zero command of a finished flight
    assert (ro["branch_ids"] >= 1_000_000).all() and ro["theta"].shape == (r, 2)


def test_shard_and_dataset_carry_source_k_beside_the_expert_samples(round1):
    from singer_core.data import SingerDataset

    cfg, plan, ctx, records = round1
    rnd = plan.dagger[0]
    ds = SingerDataset.open(ctx.store.path("dataset", rnd.dataset.key) / "dataset.zarr")
    base = SingerDataset.open(ctx.store.path("dataset", plan.dataset.key) / "dataset.zarr")
    src = np.asarray(ds["source"][...])
    windows = records[(rnd.fly[0].name, rnd.fly[0].key)]["summary"]["windows"]
    assert int((src == 1).sum()) == windows * cfg.dataset.steps
    assert int((src == 0).sum()) == base.num_samples and ds.num_samples == base.num_samples + windows * cfg.dataset.steps
    assert set(np.unique(ds.window_ids()["source"]).tolist()) == {0, 1}


def test_round_one_trains_warm_from_the_behaviour_cloned_checkpoint(round1):
    from singer_core.policy import read_checkpoint

    cfg, plan, ctx, records = round1
    history, command, onnx = plan.dagger[0].learning
    assert cfg.dagger.epochs_history == 0  # the history stage only carries the warm weights over
    bc = read_checkpoint(ctx.store.path("train_command", plan.learning[1].key) / "command.pt")["state_dict"]
    warm = read_checkpoint(ctx.store.path("train_history", history.key) / "history.pt")["state_dict"]
    assert all(torch.equal(bc[k], warm[k]) for k in bc)
    after = read_checkpoint(ctx.store.path("train_command", command.key) / "command.pt")["state_dict"]
    assert any(not torch.equal(bc[k], after[k]) for k in bc if k.startswith("command."))
    assert (ctx.store.path("onnx", onnx.key) / "policy.onnx").is_file() and plan.onnx is onnx


def test_the_state_rung_trains_on_the_rounds_aggregate_from_the_rounds_history_encoder(round1):
    """Run, not only planned: the state chain reads the last round's aggregate, and a history checkpoint holds its
    dataset's split, so it must come from the same round (the behaviour-cloned one fails the split check)."""
    from singer_core.policy import read_checkpoint
    from tasks.stage import run_stage

    cfg, plan, ctx, records = round1
    assert "policy_state" in cfg.eval.controllers
    command, export = plan.state_learning
    assert command.upstream["dataset"] == plan.dagger[-1].dataset.key
    assert command.upstream["history"] == plan.dagger[-1].learning[0].key
    for n in plan.state_learning:
        run_stage(n, ctx)
    ckpt = read_checkpoint(ctx.store.path(command.name, command.key) / "command.pt")
    hist = read_checkpoint(ctx.store.path("train_history", plan.dagger[-1].learning[0].key) / "history.pt")
    assert ckpt["config"]["command_input"] == "state"
    assert ckpt["meta"]["split_digest"] == hist["meta"]["split_digest"]
    assert ctx.store.record(export.name, export.key)["summary"]["max_abs_diff"] <= 1e-4


def test_a_worker_process_relabels_the_flights_into_the_same_windows(round1, tmp_path):
    from tasks.mpc_pool import shutdown
    from tasks.rollouts import load_rollouts
    from tasks.stage import StageContext, run_stage

    cfg, plan, ctx, records = round1
    (fly,) = plan.dagger[0].fly
    art = tmp_path / "art"
    shutil.copytree(ctx.artifacts, art, ignore=shutil.ignore_patterns("dagger_fly"))
    pooled = StageContext(str(art), threads=1, resolved=ctx.resolved, mpc_processes=1)
    saved = os.environ.get("MLFLOW_TRACKING_URI")  # as the fixture: later tests count the session store's runs
    try:
        rec = run_stage(fly, pooled)
    finally:
        shutdown()
        if saved is not None:
            os.environ["MLFLOW_TRACKING_URI"] = saved
            mlflow.set_tracking_uri(saved)
    assert rec["summary"]["labels"] == records[(fly.name, fly.key)]["summary"]["labels"] > 0
    mine, theirs = load_rollouts(art / "cache" / fly.name / fly.key), load_rollouts(ctx.store.path(fly.name, fly.key))
    assert mine.keys() == theirs.keys()
    for k in theirs:
        assert np.array_equal(mine[k], theirs[k]), k
