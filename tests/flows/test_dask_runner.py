"""`runner=dask`: the generate flow on Dask workers (prefect-dask) gives the local runner's dataset bit for bit — on
the LocalCluster of worker processes the runner starts, through the death of a worker in the middle of a task —
and attaches to an existing cluster by `runner.address`.

The reference is the session's smoke pipeline (local runner). The stages before the rollouts are copied from it
(they are not what the workers parallelise, and each costs a text-encoder load per fresh worker). The probe
(tests/flows/dask_probe.py) records which worker process executed each task, so a run that silently stayed in
this process fails, and kills a worker mid-task.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from tests.flows.dask_probe import Probe, executions

SMOKE = ["experiment=smoke"]
UPSTREAM = ("scene", "centroid", "tree", "trajectories")


def same_dataset(a: dict, b: dict) -> None:
    from singer_core.data.verify import content_digest, verify_dataset

    assert a["dataset_key"] == b["dataset_key"]
    assert a["dataset"]["samples"] == b["dataset"]["samples"] > 0 and a["rollouts"] == b["rollouts"]
    assert verify_dataset(a["dataset_path"]).ok
    assert content_digest(a["dataset_path"]) == content_digest(b["dataset_path"])


def seeded(ref_art: Path, art: Path, stages: tuple[str, ...]) -> Path:
    for stage in stages:
        shutil.copytree(ref_art / "cache" / stage, art / "cache" / stage)
    return art


def test_two_worker_processes_survive_a_worker_dying_mid_task_and_give_the_local_runners_dataset(
        smoke_pipeline, tmp_path, monkeypatch):
    """runner=dask starts a LocalCluster of 2 worker processes; the worker that starts the first rollout batch exits
    half a second into it. Dask reruns the task (and the upstream results that died with the worker) on a live
    worker; the dataset equals the local runner's. (How the batches spread over workers is Dask's scheduling, timed
    by benchmarks/bench_factory.py, not asserted here.)"""
    from flows.pipeline import generate_flow

    ref_art, ref = smoke_pipeline
    log, marker = tmp_path / "executions.jsonl", tmp_path / "killed.json"
    for k, v in {"SINGER_TEST_DASK_LOG": log, "SINGER_TEST_DASK_KILL": "rollouts_task",
                 "SINGER_TEST_DASK_KILL_MARKER": marker}.items():
        monkeypatch.setenv(k, str(v))  # worker processes inherit the environment when the cluster starts
    art = seeded(ref_art, tmp_path / "art", UPSTREAM)
    probe = Path(__file__).with_name("dask_probe.py")  # a file path: workers need not find the tests package
    out = generate_flow(SMOKE + [f"paths.artifacts={art}", "runner=dask", "runner.workers=2", "runner.threads_per_worker=1",
                                 f"runner.dask.distributed.worker.preload=[tasks.catalog,'{probe}']"])
    for stage in ("rollouts", "shard", "dataset"):  # computed on the workers
        assert out["stages"][stage] == {"computed": ref["stages"][stage]["computed"], "cached": 0}, out["stages"]
    same_dataset(out, ref)

    killed, ran = json.loads(marker.read_text()), executions(log)
    assert killed["state"] == "executing", killed  # it died in the middle of the task
    pids = {e["pid"] for e in ran}
    assert killed["pid"] in pids and len(pids) >= 2 and os.getpid() not in pids, ran  # worker processes, not this one
    reruns = [e for e in ran if e["key"] == killed["key"]]
    assert len(reruns) == 2 and reruns[1]["pid"] != killed["pid"], ran


def test_attaches_to_an_existing_cluster_by_address(smoke_pipeline, tmp_path):
    """A cluster someone else started (here an in-process one): the flow submits to it and leaves it running."""
    from distributed import Client, LocalCluster

    from flows.pipeline import generate_flow

    ref_art, ref = smoke_pipeline
    art = seeded(ref_art, tmp_path / "art", ("scene", "centroid", "tree", "trajectories", "rollouts", "shard"))
    log = tmp_path / "executions.jsonl"
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        client.register_plugin(Probe(str(log)))
        out = generate_flow(SMOKE + [f"paths.artifacts={art}", "runner=dask", f"runner.address={cluster.scheduler_address}"])
        assert client.run_on_scheduler(lambda dask_scheduler: len(dask_scheduler.workers)) == 1  # still up
    assert out["stages"]["dataset"] == {"computed": 1, "cached": 0}
    assert any("dataset_task" in e["key"] for e in executions(log))
    same_dataset(out, ref)


def test_a_bad_address_fails_at_start_up():
    from flows.config import load_config
    from singer_core.errors import ConfigError

    with pytest.raises(ConfigError, match="runner.address"):
        load_config(SMOKE + ["runner=dask", "runner.address=scheduler:8786"])
