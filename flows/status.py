"""`singer status`: which stages the next run would compute, and why, without running anything.

A stage is fresh when its key is in the store. For a stale one, the reason is found by comparing
its config slice and upstream keys with the closest record of the same stage in the store: the
changed config keys are named, or the upstream stage whose key changed, or "never computed".
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from flows.config import SingerConfig
from flows.plan import make_plan
from tasks.store import MARKER, StageStore, flatten, to_jsonable


def _leaves(obj) -> dict[str, str]:
    return {k: json.dumps(v, sort_keys=True) for k, v in flatten(obj).items()}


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


def stage_status(cfg: SingerConfig) -> list[dict]:
    """One row per stage instance of the whole DAG (generation, training, export, evaluation splits, report):
    stage, label, key, state, why."""
    store = StageStore(Path(cfg.paths.artifacts))
    stale: set[str] = set()
    rows = []
    records: dict[str, list[dict]] = {}
    for n in make_plan(cfg).nodes():
        if store.done(n.name, n.key):
            rows.append({"stage": n.name, "label": n.label, "key": n.key, "state": "fresh", "why": "cached"})
            continue
        stale.add(n.key)
        stale_up = [re.sub(r":?\d+$", "", role) for role, k in n.upstream.items() if k in stale]
        recs = records.setdefault(n.name, _records(store, n.name))
        why = explain(to_jsonable(n.config), n.upstream, recs, stale_up)
        rows.append({"stage": n.name, "label": n.label, "key": n.key, "state": "stale", "why": why})
    return rows
