"""The Prefect side of the stages: one Prefect task per declaration, all running `run_stage`.

Prefect's cache key is the node's key, but only once the stage's output exists in the artifact store: the
store is the source of truth, Prefect's persisted result an accelerator (and the "Cached" state in the UI).
Delete artifacts/cache and everything recomputes, whatever Prefect kept.
"""

from __future__ import annotations

from prefect import task

from tasks.catalog import STAGES
from tasks.stage import Node, StageContext, run_stage


def _gate(_ctx, params: dict) -> str | None:
    n: Node = params["node"]
    return f"{n.name}-{n.key}" if params["ctx"].store.done(n.name, n.key) else None


def _task_function(stage: str):
    """`<stage>_task(node, ctx)`: a module-level function per stage, so that Dask's task keys and worker logs say which
    stage runs (`rollouts_task-...`), and workers unpickle it by reference."""

    def run(node: Node, ctx: StageContext) -> dict:
        return run_stage(node, ctx)

    run.__name__ = run.__qualname__ = f"{stage}_task"
    globals()[run.__name__] = run
    return run


# One Prefect task per declared stage, named as its title in the UI.
TASKS = {s.name: task(_task_function(s.name), name=s.title, cache_key_fn=_gate) for s in STAGES}


def submit(node: Node, ctx: StageContext, wait_for: list):
    """Submit `node` to the flow run's task runner, after the futures it waits for."""
    return TASKS[node.name].submit(node, ctx, wait_for=wait_for)
