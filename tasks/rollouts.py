"""The rollout stage: the MPC expert flies a batch of branches under domain randomisation (per batch of branches)."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from singer_core.control.params import MPCParams
from singer_core.dynamics.params import DroneParams
from singer_core.sim.params import RandomizationParams, SimParams
from tasks.planning import seed_sequence
from tasks.stage import Node, Stage, StageContext, drop, node

# CasADi builds its symbolic graphs with process-global state: two threads constructing or solving
# MPC problems at once crash the process (seen as a segfault in MPCExpert.__init__). In one process the MPC
# therefore solves one thing at a time; `runner.mpc_processes` (tasks.mpc_pool) and Dask's workers are processes
# and run in parallel.
CASADI_LOCK = threading.Lock()


def _rollouts_slice(inputs: dict) -> dict:
    expert = drop(inputs["expert"], "codegen", "codegen_flags", "compiler", "cache_dir")  # how it is solved, not what
    return {**inputs, "expert": expert, "branches": list(inputs["branches"])}


def _empty(tmp: Path, window_steps: int) -> dict:
    np.savez(tmp / "rollouts.npz", states=np.zeros((0, window_steps, 10), np.float32),
             actions=np.zeros((0, window_steps, 4), np.float32), theta=np.zeros((0, 2), np.float32),
             t=np.zeros(window_steps, np.float32), branch_ids=np.zeros(0, np.int32),
             rollout_ids=np.zeros(0, np.int32), start_times=np.zeros(0))
    return {"attempted": 0, "kept": 0}


def _rollouts_body(ctx: StageContext, n: Node, tmp: Path) -> dict:
    from tasks.mpc_pool import expert_rollouts, run_job

    inp = n.inputs
    traj_path = ctx.input(n, "trajectories")
    with np.load(traj_path / "trajectories.npz") as z:
        count = int(z["count"])
    chosen = [i for i in inp["branches"] if i < count]  # batches are planned over planner.branches.num_branches
    if not chosen:
        return _empty(tmp, inp["window_steps"])
    seed = seed_sequence(inp["seed"], "rollouts", inp["fanout"])
    args = (str(ctx.input(n, "scene")), str(traj_path), chosen, inp["randomization"], inp["expert"],
            inp["drone"], inp["sim"], inp["window_steps"], seed)
    if ctx.mpc_processes > 0:  # in a worker process: its own CasADi and GIL, beside the other batches and the renders
        batch = run_job(ctx.mpc_processes, expert_rollouts, *args)
    else:
        batch = expert_rollouts(*args, lock=CASADI_LOCK)
    np.savez(tmp / "rollouts.npz", states=batch.states, actions=batch.actions, theta=batch.theta, t=batch.t,
             branch_ids=batch.branch_ids, rollout_ids=batch.rollout_ids, start_times=batch.start_times)
    return batch.stats


ROLLOUTS = Stage("rollouts", "rollout batch", "1", "rollouts",
                 "randomization, expert (what is solved, not how), drone, sim, dataset.steps, seed, fan-out, branches",
                 {"scene": "scene", "trajectories": "trajectories"}, _rollouts_body, _rollouts_slice)


def rollouts_node(scene: Node, trajectories: Node, branches: list[int], randomization: RandomizationParams,
                  expert: MPCParams, drone: DroneParams, sim: SimParams, window_steps: int, seed: int, fanout: str,
                  label: str = "") -> Node:
    inputs = {"randomization": randomization, "expert": expert, "drone": drone, "sim": sim,
              "window_steps": window_steps, "seed": seed, "fanout": fanout, "branches": list(branches)}
    return node(ROLLOUTS, inputs, label, scene=scene, trajectories=trajectories)


def load_rollouts(folder: Path) -> dict[str, np.ndarray]:
    """The arrays of a rollout batch: states [R, T, 10], actions [R, T, 4], theta [R, 2], t [T], ids [R]."""
    with np.load(Path(folder) / "rollouts.npz") as z:
        return {k: z[k] for k in z.files}
