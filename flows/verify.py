"""`singer verify [PATH] [OVERRIDES]`: check a dataset against its manifest and say what to do.

Thin: `singer_core.data.verify` does the checking; this module finds the dataset (a path, or the one
the composed config generates) and, for a dataset in the stage store, traces a bad part back to
the shard stage it was copied from, so the advice names exactly which folders to delete.
"""

from __future__ import annotations

import json
from pathlib import Path

from singer_core.data import DatasetError, VerifyReport, verify_dataset
from singer_core.data.verify import verify_part
from singer_core.errors import ConfigError
from tasks.store import MARKER, StageStore


def _resolve(args: list[str]) -> tuple[Path, Path | None]:
    """(dataset.zarr path, its dataset stage folder or None). Arguments with '=' are Hydra overrides."""
    paths = [a for a in args if "=" not in a]
    overrides = [a for a in args if "=" in a]
    if len(paths) > 1:
        raise ConfigError(f"singer verify takes one dataset path, got {paths}")
    if paths:
        p = Path(paths[0]).expanduser()
        if (p / "dataset.zarr").is_dir():  # a dataset stage folder
            return p / "dataset.zarr", p
        stage = p.parent if (p.parent / MARKER).is_file() and p.parent.parent.name == "dataset" else None
        return p, stage
    from flows.config import load_config
    from flows.plan import make_plan

    cfg = load_config(overrides)
    store = StageStore(cfg.paths.artifacts)
    key = make_plan(cfg).dataset.key
    if not store.done("dataset", key):
        raise DatasetError(f"the dataset of this config ({key}) does not exist under {store.root}; run `singer generate` "
                           "with the same overrides first, or pass a dataset path")
    return store.path("dataset", key) / "dataset.zarr", store.path("dataset", key)


def _advice(report: VerifyReport, stage: Path | None) -> str:
    if stage is None:
        return "regenerate the dataset (or restore it from a copy)"
    store = StageStore(stage.parent.parent.parent)
    record = json.loads((stage / MARKER).read_text())
    bad_shards = [k for k in record["summary"].get("part_shards", [])
                  if verify_part(store.path("shard", k) / "staging" / "part-000000")]
    if bad_shards:
        folders = " ".join(str(store.path("shard", k)) for k in bad_shards)
        return f"its source shards are damaged too: delete {stage} {folders} and rerun `singer generate`"
    return f"its source shards are sound: delete {stage} and rerun `singer generate` (it rebuilds from them)"


def verify_command(args: list[str] | None, as_json: bool = False) -> str:
    """The text to print for a sound dataset; raises DatasetError (one line, with advice) otherwise."""
    path, stage = _resolve(list(args or []))
    report = verify_dataset(path)
    if not report.ok:
        if as_json:
            print(json.dumps(report.to_dict(), indent=2))
        raise DatasetError(f"{report.line()}; {_advice(report, stage)}")
    return json.dumps(report.to_dict(), indent=2) if as_json else report.line()
