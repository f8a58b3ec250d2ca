"""The generate flow on the smoke preset: what a config change re-runs, and what it reuses."""

from __future__ import annotations

import numpy as np
import pytest

SMOKE = ["experiment=smoke"]


@pytest.fixture(scope="module")
def flow(prefect_server):
    from flows.pipeline import generate_flow

    return generate_flow


def computed(summary: dict) -> dict[str, int]:
    return {st: d["computed"] for st, d in summary["stages"].items() if d["computed"]}


def test_cache_behaviour_across_config_changes(flow, tmp_path):
    art = [f"paths.artifacts={tmp_path}"]
    first = flow(SMOKE + art)
    assert first["dataset"]["samples"] > 0 and first["dataset"]["samples"] % 40 == 0
    assert all(d["cached"] == 0 for d in first["stages"].values())

    # An unchanged rerun computes nothing.
    again = flow(SMOKE + art)
    assert computed(again) == {} and again["dataset_key"] == first["dataset_key"]

    # A randomisation change re-runs rollouts and everything downstream; scenes, centroids, trees do not.
    from flows.config import load_config
    from flows.status import stage_status

    change = SMOKE + art + ["randomization.position_noise=0.3"]
    predicted = {(r["stage"], r["key"]) for r in stage_status(load_config(change)) if r["state"] == "stale"}
    rnd = flow(change)
    assert set(computed(rnd)) == {"rollouts", "shard", "dataset"}
    assert rnd["dataset_key"] != first["dataset_key"]
    # ... and `singer status` predicted exactly that set.
    from flows.plan import make_plan

    plan = make_plan(load_config(change))
    downstream = {(n.name, n.key) for n in plan.generation() if n.name in {"rollouts", "shard", "dataset"}}
    later = {(n.name, n.key) for n in [*plan.learning, *plan.state_learning, *plan.evaluation]}
    assert {st for st, _ in later} == {"train_history", "train_command", "onnx", "train_command_state", "onnx_state",
                                       "evaluate_split", "evaluate"}
    assert predicted == downstream | later  # training, export, each split and the report follow the new dataset
    assert sum(rnd["stages"][s]["computed"] for s in rnd["stages"]) == len(downstream)

    # A new query adds its own centroid / tree / trajectories / rollouts / shards; existing ones are reused.
    add = SMOKE + art + ["queries.targets=[{scene: office, query: office chair},{scene: office, query: potted plant}]"]
    more = flow(add)
    c = computed(more)
    assert c["centroid"] == 1 and c["tree"] == 1 and c["trajectories"] == 1 and c["dataset"] == 1
    assert more["stages"]["tree"]["cached"] == 1 and more["stages"]["scene"]["cached"] == 1
    assert more["stages"]["shard"]["cached"] == first["stages"]["shard"]["computed"]


def test_same_config_gives_identical_datasets(flow, tmp_path):
    from singer_core.data import SingerDataset

    a = flow(SMOKE + [f"paths.artifacts={tmp_path / 'a'}"])
    b = flow(SMOKE + [f"paths.artifacts={tmp_path / 'b'}"])
    da, db = SingerDataset.open(a["dataset_path"]), SingerDataset.open(b["dataset_path"])
    for name in ("image", "state", "action", "theta", "semantic", "rollout_id"):
        assert np.array_equal(np.asarray(da[name][:]), np.asarray(db[name][:])), name
    assert not np.isnan(np.asarray(da["state"][:])).any()


def test_generate_ends_with_the_stage_summaries_and_its_peak_memory(smoke_pipeline, tmp_path):
    """`singer generate` prints the stage table, the dataset line, then its peak RSS (this process and children)."""
    import os
    import re
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    ref_art, _ = smoke_pipeline
    for stage in ("scene", "centroid", "tree", "trajectories", "rollouts"):  # the shards and dataset are computed
        shutil.copytree(ref_art / "cache" / stage, tmp_path / "cache" / stage)
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": str(root)}
    res = subprocess.run([sys.executable, "-m", "flows.cli", "generate", *SMOKE, "runner=inline",
                          f"paths.artifacts={tmp_path}"], cwd=root, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.strip().splitlines()
    # Without a terminal, one log line per stage instance comes first ("[  12.3 s] shard ..."), then the summary.
    assert ["stage", "computed", "cached"] in [ln.split() for ln in lines] and any(ln.startswith("dataset: ") for ln in lines)
    assert re.fullmatch(r"shard +[1-9]\d* +0", next(ln for ln in lines if ln.startswith("shard ")))
    m = re.fullmatch(r"peak RSS: ([\d,]+) MiB this process, ([\d,]+) MiB largest finished child process", lines[-1])
    assert m and 100 < int(m.group(1).replace(",", "")) < 64_000, lines[-1]
