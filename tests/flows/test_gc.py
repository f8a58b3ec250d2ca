"""`singer gc`: what nothing refers to goes, what the config, --keep configs and MLflow runs use stays, and a gc
killed midway leaves nothing that looks finished."""

from __future__ import annotations

import json
import shutil

SMOKE = ["experiment=smoke"]


def _orphan(art, stage: str, key: str, upstream: dict | None = None) -> None:
    d = art / "cache" / stage / key
    d.mkdir(parents=True)
    (d / "payload.bin").write_bytes(b"x" * 1000)
    (d / "stage.json").write_text(json.dumps({"stage": stage, "key": key, "config": {}, "upstream": upstream or {},
                                              "summary": {}}))


def test_gc_removes_only_unreferenced_outputs(smoke_pipeline, tmp_path, monkeypatch):
    from flows.config import load_config
    from flows.gc import collect
    from flows.plan import make_plan
    from tasks.store import StageStore

    ref_art, _ = smoke_pipeline
    art = tmp_path / "art"
    shutil.copytree(ref_art / "cache", art / "cache")
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'empty-mlflow.db'}")  # no runs: only configs keep
    ov = SMOKE + [f"paths.artifacts={art}"]
    plan = make_plan(load_config(ov))
    _orphan(art, "rollouts", "0" * 20)
    _orphan(art, "perceive", "1" * 20, {"rollouts": "0" * 20})  # a stage that no longer exists (folded into shard)

    dry = collect(ov, [], dry_run=True)
    assert {st: d["outputs"] for st, d in dry["removed"].items()} == {"rollouts": 1, "perceive": 1}
    assert all(d["bytes"] > 1000 for d in dry["removed"].values())
    assert (art / "cache" / "rollouts" / ("0" * 20)).is_dir()  # a dry run removes nothing

    # A gc killed after its rename: the folder is no longer a finished stage, and the next gc clears it.
    store = StageStore(art)
    (art / "cache" / "tree" / ".gc-deadbeef").mkdir()
    report = collect(ov, [], dry_run=False)
    assert set(report["removed"]) == {"rollouts", "perceive"} and not (art / "cache" / "tree" / ".gc-deadbeef").exists()
    assert all(store.done(n.name, n.key) for n in plan.nodes())  # the whole plan survives
    assert not store.done("rollouts", "0" * 20)

    # Another config's stages go unless it is listed with --keep.
    other = SMOKE + [f"paths.artifacts={art}", "randomization.position_noise=0.3"]
    changed = {(n.name, n.key) for n in make_plan(load_config(other)).generation()}
    for st, k in changed:
        if not store.done(st, k):
            _orphan(art, st, k)
    kept = collect(ov, [other], dry_run=False)
    assert kept["removed"] == {} and all(store.done(st, k) for st, k in changed)


def test_gc_keeps_what_mlflow_runs_refer_to_and_their_upstream(smoke_pipeline, tmp_path):
    from flows.config import load_config
    from flows.gc import collect
    from flows.plan import make_plan
    from tasks.store import StageStore

    ref_art, summary = smoke_pipeline
    art = tmp_path / "art"
    shutil.copytree(ref_art / "cache", art / "cache")
    shutil.copy(ref_art / "mlflow.db", art / "mlflow.db")
    # Another config (a different seed) refers to none of the pipeline's stages, but its MLflow runs do.
    other = SMOKE + [f"paths.artifacts={art}", "seed=7"]
    report = collect(other, [], dry_run=False)
    store = StageStore(art)
    train = summary["learn"]["train_command"]["key"]
    assert store.done("train_command", train) and store.done("dataset", summary["dataset_key"])
    assert all(store.done(n.name, n.key) for n in make_plan(load_config(SMOKE + [f"paths.artifacts={art}"])).nodes())
    assert report["removed"] == {}
