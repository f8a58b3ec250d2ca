"""The MPC's work in worker processes (`runner.mpc_processes`): expert rollouts and DAgger relabelling.

Why: CasADi is not thread-safe, so in one process every MPC solve runs under `CASADI_LOCK`, holding the GIL besides.
The rollout batches of generation were therefore one chain (each batch 3x its CPU time in wall, sharing the GIL and
the cores with the render threads), and in the standard preset's DAgger rounds the relabelling held that lock ~95 % of
the time while the other flight stages waited. A worker process has its own CasADi and its own GIL: rollout batches run
beside each other and beside the renders, relabelling beside the flights. The numbers are the same (the same code on
the same inputs; tests/flows/test_mpc_pool.py, tests/flows/test_dagger_round.py).

The workers are spawned (never forked from a process that runs threads) once per process at the first job, each
builds the MPC once per configuration, and they end with the process that started them (`tasks.lifetime.die_with`),
a `singer` killed with SIGKILL included.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import threading
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # (no numpy here: a worker must set its thread count before numpy loads)
    import numpy as np

    from singer_core.control.params import MPCParams, TreeExpertParams
    from singer_core.dynamics.params import DroneParams
    from singer_core.planning.params import TrajectoryParams
    from singer_core.sim.params import RandomizationParams, SimParams
    from singer_core.sim.rollouts import RolloutBatch

_POOL: ProcessPoolExecutor | None = None
_POOL_SIZE = 0
_POOL_LOCK = threading.Lock()
_EXPERTS: dict[bytes, Any] = {}  # in a worker: MPC (+ tree expert) per configuration (building the MPC takes seconds)
_SIMS: dict[bytes, Any] = {}  # in a worker: the last simulators (a scene and its collision tree), by scene file
_IN_WORKER = False  # set by the worker initializer: what only a worker caches


def _init_worker(parent: int) -> None:
    from tasks.lifetime import die_with

    global _IN_WORKER
    _IN_WORKER = True
    die_with(parent, kernel_signal=False)  # spawned from a stage's thread, which may end long before the process
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # before the first job imports numpy:
        os.environ.setdefault(var, "1")  # one core's worth of work each, no thread teams


def _mpc(mpc: MPCParams, drone: DroneParams):
    from singer_core.control import MPCExpert

    key = pickle.dumps(("mpc", mpc, drone))
    if key not in _EXPERTS:
        _EXPERTS[key] = MPCExpert(mpc, drone)
    return _EXPERTS[key]


def _expert(mpc: MPCParams, drone: DroneParams, tree_expert: TreeExpertParams, trajectory: TrajectoryParams):
    from singer_core.control import TreeExpert

    key = pickle.dumps((mpc, drone, tree_expert, trajectory))
    if key not in _EXPERTS:
        _EXPERTS[key] = TreeExpert(tree_expert, _mpc(mpc, drone), trajectory)
    return _EXPERTS[key]


def expert_rollouts(scene_folder: str, trajectories_path: str, branches: list[int], randomization: RandomizationParams,
                    mpc: MPCParams, drone: DroneParams, sim: SimParams, window_steps: int,
                    seed: np.random.SeedSequence, lock: threading.Lock | None = None) -> RolloutBatch:
    """The rollout stage's work: fly `branches` of the trajectories under domain randomisation with the MPC. The same
    call in a worker (its cached MPC and simulators) and in the stage's thread, which passes the CasADi `lock`: the
    MPC is then built and solved under it, the scene and trajectories loaded outside it."""
    from singer_core.control import MPCExpert
    from singer_core.render.camera import CameraParams
    from singer_core.sim import Simulator
    from singer_core.sim.params import RolloutParams
    from singer_core.sim.rollouts import randomized_rollouts
    from tasks.planning import load_trajectories
    from tasks.scene import load_scene

    key = pickle.dumps((scene_folder, drone, sim))
    simulator = _SIMS.get(key)
    if simulator is None:
        cam = CameraParams(width=8, height=8, hfov_deg=90.0, near=0.05, far=100.0)  # metrics only; no rendering
        simulator = Simulator(load_scene(Path(scene_folder)), drone, cam, sim)
        if _IN_WORKER:  # a worker keeps a few scenes' simulators (it sees every scene of the run)
            if len(_SIMS) >= 4:
                _SIMS.pop(next(iter(_SIMS)))
            _SIMS[key] = simulator
    every = load_trajectories(Path(trajectories_path), drone)
    trajs = [every[i] for i in branches]
    params = RolloutParams(window_steps, mpc.max_tracking_error)
    if lock is None:
        return randomized_rollouts(trajs, branches, simulator, _mpc(mpc, drone), randomization, params, seed)
    with lock:
        return randomized_rollouts(trajs, branches, simulator, MPCExpert(mpc, drone), randomization, params, seed)


def relabel_job(mpc: MPCParams, drone: DroneParams, tree_expert: TreeExpertParams, trajectory: TrajectoryParams,
                tree_path: str, solid_points: np.ndarray, flights: list, window_steps: int, dt: float):
    """`dagger_batch` of `flights` with the expert these parameters build, in whichever process runs it."""
    from singer_core.control import ExpertMap
    from singer_core.evaluation import dagger_batch
    from singer_core.planning import Tree

    expert = _expert(mpc, drone, tree_expert, trajectory)
    emap = ExpertMap.build(Tree.load(Path(tree_path)), solid_points)
    return dagger_batch(expert, emap, flights, window_steps, dt)


def _forget_after_fork() -> None:
    """In a forked child: the parent's pool is the parent's (its queues and workers); the child starts its own."""
    global _POOL, _POOL_LOCK
    _POOL, _POOL_LOCK = None, threading.Lock()


os.register_at_fork(after_in_child=_forget_after_fork)


def mpc_pool(processes: int) -> ProcessPoolExecutor:
    """This process's pool of `processes` MPC workers, started at the first call (a different size, or a pool broken
    by a worker that died, is replaced)."""
    global _POOL, _POOL_SIZE
    with _POOL_LOCK:
        if _POOL is None or _POOL_SIZE != processes or getattr(_POOL, "_broken", False):
            if _POOL is not None:
                _POOL.shutdown(wait=False, cancel_futures=True)
            _POOL = ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn"),
                                        initializer=_init_worker, initargs=(os.getpid(),))
            _POOL_SIZE = processes
        return _POOL


def run_job(processes: int, fn, *args):
    """fn(*args) in a worker of this process's pool. A worker that died (the OOM killer, a signal) breaks the whole
    pool: then a new pool runs the job once more, and a second death is the stage's error."""
    try:
        return mpc_pool(processes).submit(fn, *args).result()
    except BrokenProcessPool:
        return mpc_pool(processes).submit(fn, *args).result()


def shutdown() -> None:
    """Stop the workers (the next job starts new ones)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is not None:
            _POOL.shutdown(wait=True, cancel_futures=True)
            _POOL = None
