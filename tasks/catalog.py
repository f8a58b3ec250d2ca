"""Every declared stage, in DAG order: the one list the docs' declaration table, the tests and Dask's worker
preload read. Adding a stage means declaring it in its family module and listing it here."""

from __future__ import annotations

from tasks.dagger import DAGGER_FLY
from tasks.dataset import DATASET
from tasks.evaluation import EVALUATE_SPLIT, REPORT
from tasks.perception import SHARD
from tasks.planning import TRAJECTORIES, TREE
from tasks.rollouts import ROLLOUTS
from tasks.scene import CENTROID, SCENE
from tasks.stage import Stage
from tasks.training import ONNX, ONNX_STATE, TRAIN_COMMAND, TRAIN_COMMAND_STATE, TRAIN_HISTORY

STAGES: tuple[Stage, ...] = (SCENE, CENTROID, TREE, TRAJECTORIES, ROLLOUTS, SHARD, DATASET, TRAIN_HISTORY, TRAIN_COMMAND,
                             ONNX, TRAIN_COMMAND_STATE, ONNX_STATE, DAGGER_FLY, EVALUATE_SPLIT, REPORT)
BY_NAME: dict[str, Stage] = {s.name: s for s in STAGES}


def declaration_table() -> str:
    """The markdown table of every stage (family, stage, what it reads, upstream, version), made from the declarations."""
    rows = ["| family | stage | reads | upstream | version |", "|---|---|---|---|---|"]
    for s in STAGES:
        ups = ", ".join(f"every {stage}" if role.endswith("*") else stage if role == stage else f"{role} ({stage})"
                        for role, stage in s.upstream.items())
        rows.append(f"| {s.family} | `{s.name}` ({s.title}) | {s.reads} | {ups or '—'} | {s.version} |")
    return "\n".join(rows)
