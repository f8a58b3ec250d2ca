"""Which executor runs the stages (config group `runner`): in this process without Prefect (inline), the
flow's Prefect thread pool (local), or Dask through prefect-dask — a LocalCluster of worker processes, or an
existing cluster by address. All of them run the same nodes through `tasks.stage.run_stage`, so the store,
the keys and the outputs are the same whichever runs them.

The flows compose their config inside the flow run (so a deployment triggered from the Prefect UI can
take any override, `runner=dask` included). Prefect has entered the flow's default task runner by then,
so `stage_runner` starts the configured one and makes it the flow run's runner for the submissions
made inside it.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from contextlib import contextmanager

from prefect.context import FlowRunContext
from prefect.task_runners import TaskRunner

from flows.config import SingerConfig
from flows.progress import StageProgress
from tasks.stage import Node, StageContext, run_stage
from tasks.store import flatten


def dask_task_runner(cfg: SingerConfig) -> TaskRunner:
    """A fresh (not yet started) prefect-dask runner for `cfg.runner` (kind dask)."""
    from prefect_dask import DaskTaskRunner

    r = cfg.runner
    if r.address:  # validated at start-up (RunnerParams)
        return DaskTaskRunner(address=r.address)
    # Processes, not threads: CasADi graph construction is not thread-safe (tasks/rollouts.py serialises it
    # per process), and CPU splatting wants one torch thread per core.
    return DaskTaskRunner(cluster_kwargs={"n_workers": r.workers, "threads_per_worker": r.threads_per_worker,
                                          "processes": True, "dashboard_address": None})


@contextmanager
def stage_runner(cfg: SingerConfig) -> Iterator[TaskRunner]:
    """Inside a flow run: submit tasks to the runner `cfg.runner` names; shut it down on exit.

    Futures must be resolved before the block ends (a Dask LocalCluster closes with it).
    """
    ctx = FlowRunContext.get()
    if ctx is None:
        raise RuntimeError("stage_runner() must be used inside a Prefect flow run")
    if cfg.runner.kind == "local":  # the flow's own thread pool, already running
        yield ctx.task_runner
        return
    # Dask logs every worker start and stop at INFO: keep the terminal to warnings (workers inherit the variable).
    os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "warning")
    import dask
    import distributed  # its defaults must be loaded before they are overridden, or leaving the block drops them

    logging.getLogger(distributed.__name__).setLevel(os.environ["DASK_LOGGING__DISTRIBUTED"].upper())
    saved = ctx.task_runner
    # The cluster starts lazily, at the first submission: the settings must hold for the whole block.
    with dask.config.set(flatten(cfg.runner.dask)), dask_task_runner(cfg) as runner:
        ctx.task_runner = runner
        try:
            yield runner
        finally:
            ctx.task_runner = saved


def execute(cfg: SingerConfig, ctx: StageContext, nodes: list[Node], progress: StageProgress, inline: bool = False) -> None:
    """Run `nodes` (upstream first) on `cfg.runner`; raises the first failure.

    inline: one after the other in this process, no Prefect at all (a locked-down GPU node, a debugger, or a rerun
    with nothing stale). Otherwise inside the current flow run: each node is submitted as its stage's Prefect task,
    waiting for the futures of the upstream nodes submitted with it (the DAG's edges are the nodes' upstream keys).
    """
    store = ctx.store
    if inline or cfg.runner.kind == "inline":
        with progress:
            for n in nodes:
                progress.run_inline(n.name, n.label, store.done(n.name, n.key), lambda n=n: run_stage(n, ctx))
        return
    from tasks.prefect_tasks import submit
    from tasks.stage import set_schedule

    local = cfg.runner.kind == "local"
    set_schedule({"planning": cfg.runner.planning_slots if local else 0,
                  "dagger": cfg.runner.dagger_slots if local else 0,
                  "render": cfg.runner.render_slots if local else 0}, nodes)
    with stage_runner(cfg), progress:
        futures: dict[str, object] = {}
        cached: set[int] = set()
        for n in nodes:
            done = store.done(n.name, n.key)
            f = submit(n, ctx, [futures[k] for k in n.upstream.values() if k in futures])
            futures[n.key] = f
            if done:
                cached.add(id(f))
            progress.track(f, n.name, n.label)
        progress.drain(cached)
