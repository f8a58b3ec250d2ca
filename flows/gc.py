"""`singer gc [OVERRIDES] [--keep OVERRIDES]... [--dry-run]`: remove stage outputs nothing refers to.

What is kept: every stage instance of the composed config's plan, of each `--keep` config (one quoted string of
overrides each), and of every MLflow run in the store (a run's `stage`/`key` tags name its stage instance); with all
of them, everything upstream of them (read from the kept records, so outputs of older code versions that a run
still points to stay). Everything else under `cache/<stage>/` goes, as `dvc gc` does.

A removal first renames the folder to `.gc-<key>` (atomic: from then on the store no longer sees the stage as done),
then deletes it; a `singer gc` killed midway leaves only such folders, which the next one removes.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from flows.config import load_config
from flows.plan import make_plan
from tasks.scene import scene_node
from tasks.store import MARKER, StageStore, regular_files

GC_PREFIX = ".gc-"


def freed_bytes(doomed: dict[str, list[Path]]) -> dict[str, int]:
    """Bytes that removing the `doomed` outputs (stage -> folders) gives back, per stage. An inode counts once, and
    only where every one of its links is doomed: the datasets' image and semantic files are hard links to the
    shards', so removing a dataset whose shards stay frees only its own files. A file shared by doomed outputs of
    two stages counts in the first stage (sorted) that holds it."""
    inodes: dict[tuple[int, int], list] = {}  # (dev, ino) -> [size, links, links seen, stage]
    for stage in sorted(doomed):
        for out in doomed[stage]:
            for st in regular_files(out):
                rec = inodes.setdefault((st.st_dev, st.st_ino), [st.st_size, st.st_nlink, 0, stage])
                rec[2] += 1
    freed = dict.fromkeys(doomed, 0)
    for size, links, seen, stage in inodes.values():
        if seen >= links:
            freed[stage] += size
    return freed


def _mlflow_keys(artifacts: str) -> set[tuple[str, str]]:
    """(stage, key) of every MLflow run in the artifacts root's store that was made by a stage."""
    import mlflow

    db = Path(artifacts).resolve() / "mlflow.db"
    if "MLFLOW_TRACKING_URI" not in os.environ and not db.is_file():
        return set()
    client = mlflow.MlflowClient(os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{db}")
    out = set()
    for exp in client.search_experiments():
        for run in client.search_runs([exp.experiment_id], max_results=50_000):
            tags = run.data.tags
            if tags.get("stage") and tags.get("key"):
                out.add((tags["stage"], tags["key"]))
    return out


def _closure(store: StageStore, roots: set[tuple[str, str]]) -> set[tuple[str, str]]:
    """roots and everything upstream of them, following the upstream keys in the stage records."""
    by_key: dict[str, str] = {}  # key -> stage, for the records' upstream keys (which name roles, not stages)
    for marker in store.root.glob(f"*/*/{MARKER}"):
        by_key[marker.parent.name] = marker.parent.parent.name
    keep, todo = set(), list(roots)
    while todo:
        stage, key = todo.pop()
        if (stage, key) in keep:
            continue
        keep.add((stage, key))
        if store.done(stage, key):
            for up in store.record(stage, key).get("upstream", {}).values():
                if up in by_key:
                    todo.append((by_key[up], up))
    return keep


def _referenced(overrides: list[str]) -> set[tuple[str, str]]:
    """The plan's stage instances, and the scenes its evaluation stages build as they fly."""
    plan = make_plan(load_config(overrides))
    nodes = plan.nodes()
    scenes = [scene_node(spec) for n in plan.evaluation for spec in n.inputs.get("scenes", {}).values()]
    return {(n.name, n.key) for n in [*nodes, *scenes]}


def collect(overrides: list[str], keep_configs: list[list[str]], dry_run: bool) -> dict:
    """Remove (or with dry_run list) unreferenced stage outputs; returns counts and bytes per stage."""
    cfg = load_config(overrides)
    store = StageStore(cfg.paths.artifacts)
    roots = _referenced(overrides)
    for ov in keep_configs:
        roots |= _referenced(ov)
    roots |= _mlflow_keys(cfg.paths.artifacts)
    keep = _closure(store, roots)
    freed: dict[str, dict[str, int]] = {}
    if not store.root.is_dir():
        return {"removed": freed, "kept": 0, "dry_run": dry_run}
    kept = 0
    doomed: dict[str, list[Path]] = {}
    for stage_dir in sorted(p for p in store.root.iterdir() if p.is_dir()):
        for leftover in stage_dir.glob(f"{GC_PREFIX}*"):  # an earlier gc that was killed midway
            if not dry_run:
                shutil.rmtree(leftover, ignore_errors=True)
        for out in sorted(p for p in stage_dir.iterdir() if p.is_dir() and not p.name.startswith(".")):
            if (stage_dir.name, out.name) in keep:
                kept += 1
            else:
                doomed.setdefault(stage_dir.name, []).append(out)
    for stage, nbytes in freed_bytes(doomed).items():
        freed[stage] = {"outputs": len(doomed[stage]), "bytes": nbytes}
    if not dry_run:
        for out in (o for outs in doomed.values() for o in outs):
            gone = out.with_name(f"{GC_PREFIX}{out.name}")
            os.replace(out, gone)  # no longer done from here on
            shutil.rmtree(gone)
    return {"removed": freed, "kept": kept, "dry_run": dry_run}


def format_report(report: dict) -> str:
    lines = []
    verb = "would free" if report["dry_run"] else "freed"
    total = sum(d["bytes"] for d in report["removed"].values())
    for stage, d in report["removed"].items():
        lines.append(f"{stage:<16} {d['outputs']:>5} outputs  {d['bytes'] / 1e6:10.1f} MB")
    n = sum(d["outputs"] for d in report["removed"].values())
    lines.append(f"{verb} {total / 1e6:.1f} MB in {n} stage outputs; kept {report['kept']} "
                 "(the config's plan, --keep configs, MLflow runs and their upstream)")
    return "\n".join(lines)


def as_json(report: dict) -> str:
    return json.dumps(report, indent=2)
