"""DAgger relabelling in worker processes (`runner.relabel_processes`).

Why: CasADi is not thread-safe, so in one process every relabelling (the tree expert's MPC solve for each visited
state) runs under `CASADI_LOCK`, holding the GIL besides. In the standard preset's rounds that lock was held ~95 % of
the time while the flights of the other DAgger stages waited, and the box ran at ~80 % of its two cores. A worker
process has its own CasADi and its own GIL: relabelling runs beside the flights. The labels are the same numbers
(the same code on the same inputs; tests/flows/test_relabel_pool.py).

The workers are spawned (never forked from a process that runs threads) once per process at the first relabelling,
each builds the MPC once per expert configuration, and they end with the process that started them
(`tasks.lifetime.die_with`), a `singer` killed with SIGKILL included.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import threading
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # (no numpy here: a worker must set its thread count before numpy loads)
    import numpy as np

    from singer_core.control.params import MPCParams, TreeExpertParams
    from singer_core.dynamics.params import DroneParams
    from singer_core.planning.params import TrajectoryParams

_POOL: ProcessPoolExecutor | None = None
_POOL_SIZE = 0
_POOL_LOCK = threading.Lock()
_EXPERTS: dict[bytes, Any] = {}  # in a worker: MPC + tree expert per configuration (building the MPC takes seconds)


def _init_worker(parent: int) -> None:
    from tasks.lifetime import die_with

    die_with(parent)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # before the first job imports numpy:
        os.environ.setdefault(var, "1")  # one core's worth of work each, no thread teams


def _expert(mpc: MPCParams, drone: DroneParams, tree_expert: TreeExpertParams, trajectory: TrajectoryParams):
    from singer_core.control import MPCExpert, TreeExpert

    key = pickle.dumps((mpc, drone, tree_expert, trajectory))
    if key not in _EXPERTS:
        _EXPERTS[key] = TreeExpert(tree_expert, MPCExpert(mpc, drone), trajectory)
    return _EXPERTS[key]


def relabel_job(mpc: MPCParams, drone: DroneParams, tree_expert: TreeExpertParams, trajectory: TrajectoryParams,
                tree_path: str, solid_points: np.ndarray, flights: list, window_steps: int, dt: float):
    """`dagger_batch` of `flights` with the expert these parameters build, in whichever process runs it."""
    from singer_core.control import ExpertMap
    from singer_core.evaluation import dagger_batch
    from singer_core.planning import Tree

    expert = _expert(mpc, drone, tree_expert, trajectory)
    emap = ExpertMap.build(Tree.load(Path(tree_path)), solid_points)
    return dagger_batch(expert, emap, flights, window_steps, dt)


def relabel_pool(processes: int) -> ProcessPoolExecutor:
    """This process's pool of `processes` relabelling workers, started at the first call (a different size
    replaces it)."""
    global _POOL, _POOL_SIZE
    with _POOL_LOCK:
        if _POOL is None or _POOL_SIZE != processes:
            if _POOL is not None:
                _POOL.shutdown(wait=False, cancel_futures=True)
            _POOL = ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn"),
                                        initializer=_init_worker, initargs=(os.getpid(),))
            _POOL_SIZE = processes
        return _POOL


def shutdown() -> None:
    """Stop the workers (the next relabelling starts new ones)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is not None:
            _POOL.shutdown(wait=True, cancel_futures=True)
            _POOL = None
