"""`singer status`: which stages the next run would compute, and why, without running anything.

A stage is fresh when its key is in the store. For a stale one, the reason is found by comparing
its config slice and upstream keys with the closest record of the same stage in the store: the
changed config keys are named, or the upstream stage whose key changed, or "never computed".
"""

from __future__ import annotations

import json
from pathlib import Path

from flows.config import SingerConfig
from flows.plan import plan_generate
from tasks.store import MARKER, StageStore, _jsonable


def _leaves(obj, prefix: str = "") -> dict[str, object]:
    if isinstance(obj, dict):
        out: dict[str, object] = {}
        for k, v in obj.items():
            out.update(_leaves(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: json.dumps(obj, sort_keys=True)}


def _records(store: StageStore, stage: str) -> list[dict]:
    folder = store.root / stage
    if not folder.is_dir():
        return []
    out = []
    for marker in folder.glob(f"*/{MARKER}"):
        try:
            out.append(json.loads(marker.read_text()))
        except (OSError, ValueError):
            continue
    return out


def explain(new_config: dict, new_upstream: dict, records: list[dict], stale_upstream: list[str]) -> str:
    if stale_upstream:
        return "upstream stale: " + ", ".join(sorted(set(stale_upstream)))
    if not records:
        return "never computed"
    new = _leaves(new_config)

    def distance(rec: dict) -> int:
        old = _leaves(rec.get("config", {}))
        ups = rec.get("upstream", {})
        return sum(old.get(k) != v for k, v in new.items()) + len(old.keys() - new.keys()) \
            + sum(ups.get(k) != v for k, v in new_upstream.items())

    best = min(records, key=distance)
    old = _leaves(best.get("config", {}))
    changed = [k for k, v in new.items() if old.get(k) != v] + sorted(old.keys() - new.keys())
    ups = [k for k, v in new_upstream.items() if best.get("upstream", {}).get(k) != v]
    parts = []
    if changed:
        shown = ", ".join(f"{k}: {old.get(k, '-')} -> {new.get(k, '-')}" for k in changed[:4])
        parts.append("config changed: " + shown + (f" (+{len(changed) - 4} more)" if len(changed) > 4 else ""))
    if ups:
        parts.append("upstream changed: " + ", ".join(ups))
    return "; ".join(parts) or "output missing"


def _learn_and_eval(cfg: SingerConfig, dataset: str, slices: dict) -> list[tuple[str, str, str]]:
    """(stage, key, label) of training, export, every evaluation split and the report; fills in their
    (config slice, upstream keys) as their run functions record them."""
    from flows.evaluate import _report_slice, _report_upstream, eval_key, split_keys, split_slice
    from flows.learn import learn_keys

    keys = learn_keys(cfg, dataset)
    slices[("train_history", keys["train_history"])] = ({"train": cfg.train}, {"dataset": dataset})
    slices[("train_command", keys["train_command"])] = ({"train": cfg.train},
                                                        {"dataset": dataset, "history": keys["train_history"]})
    slices[("onnx", keys["onnx"])] = ({}, {"command": keys["train_command"]})
    rows = [("train_history", keys["train_history"], "history encoder"),
            ("train_command", keys["train_command"], "command policy"), ("onnx", keys["onnx"], "ONNX export")]
    splits = split_keys(cfg, keys["onnx"])
    for name, k in splits.items():
        slices[("evaluate_split", k)] = (split_slice(cfg, name), {"onnx": keys["onnx"]})
        rows.append(("evaluate_split", k, f"split {name}"))
    report = eval_key(cfg, keys["onnx"], splits)
    slices[("evaluate", report)] = (_report_slice(cfg), _report_upstream(splits))
    rows.append(("evaluate", report, "report"))
    return rows


def stage_status(cfg: SingerConfig) -> list[dict]:
    """One row per stage instance of the whole DAG (generation, training, export, evaluation splits, report):
    stage, label, key, state, why."""
    from tasks import stages as S

    store = StageStore(Path(cfg.paths.artifacts))
    plan = plan_generate(cfg)
    # (config slice, upstream keys) per stage instance, mirroring what each run_* records.
    slices: dict[tuple[str, str], tuple[dict, dict]] = {}
    for tp in plan.targets:
        fan = f"{tp.scene_name}|{tp.query}"
        slices[("scene", tp.scene)] = (plan.specs[tp.scene_name], {})
        slices[("centroid", tp.centroid)] = ({"query": tp.query, "semantics": cfg.semantics}, {"scene": tp.scene})
        slices[("tree", tp.tree)] = (S._tree_slice(plan.inputs["tree"](fan)), {"scene": tp.scene, "centroid": tp.centroid})
        slices[("trajectories", tp.trajectories)] = (
            S._traj_slice(plan.inputs["trajectory"]), {"scene": tp.scene, "centroid": tp.centroid, "tree": tp.tree})
        from flows.plan import rollout_inputs

        ro = rollout_inputs(cfg, fan)
        for b, rk, pk, sk in zip(tp.batches, tp.rollouts, tp.perceive, tp.shards):
            slices[("rollouts", rk)] = (S._rollout_slice(ro, b), {"scene": tp.scene, "trajectories": tp.trajectories})
            slices[("perceive", pk)] = (S._perceive_slice(plan.inputs["perceive"]),
                                        {"scene": tp.scene, "centroid": tp.centroid, "rollouts": rk})
            slices[("shard", sk)] = ({"dataset": cfg.dataset, "ids": {"scene": tp.scene_name, "query": tp.query}},
                                     {"rollouts": rk, "perceive": pk})
    shards = [s for tp in plan.targets for s in tp.shards]
    slices[("dataset", plan.dataset)] = ({"dataset": cfg.dataset}, {f"shard{i:05d}": k for i, k in enumerate(shards)})
    later = _learn_and_eval(cfg, plan.dataset, slices)

    stale: set[str] = set()
    rows = []
    cache: dict[str, list[dict]] = {}
    for stage, key, label in [*plan.stage_keys(), *later]:
        config, upstream = slices[(stage, key)]
        if store.done(stage, key):
            rows.append({"stage": stage, "label": label, "key": key, "state": "fresh", "why": "cached"})
            continue
        stale.add(key)
        stale_up = [name.rstrip("0123456789") for name, k in upstream.items() if k in stale]
        recs = cache.setdefault(stage, _records(store, stage))
        why = explain(_jsonable(config), upstream, recs, stale_up)
        rows.append({"stage": stage, "label": label, "key": key, "state": "stale", "why": why})
    return rows
