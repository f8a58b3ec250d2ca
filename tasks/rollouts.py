"""The rollout stage: the MPC expert flies a batch of branches under domain randomisation (per batch of branches)."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from singer_core.control.params import MPCParams
from singer_core.dynamics.params import DroneParams
from singer_core.render.camera import CameraParams
from singer_core.sim.params import RandomizationParams, RolloutParams, SimParams
from tasks.planning import load_trajectories, seed_sequence
from tasks.scene import load_scene
from tasks.stage import Node, Stage, StageContext, drop, node

# CasADi builds its symbolic graphs with process-global state: two threads constructing or solving
# MPC problems at once crash the process (seen as a segfault in MPCExpert.__init__). Thread runners
# therefore fly one rollout batch at a time per process; Dask workers are processes and run in parallel.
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
    from singer_core.control import MPCExpert  # CasADi and torch: imported by the body, not by planning
    from singer_core.sim import Simulator
    from singer_core.sim.rollouts import randomized_rollouts

    inp = n.inputs
    sc = load_scene(ctx.input(n, "scene"))
    trajs = load_trajectories(ctx.input(n, "trajectories"), inp["drone"])
    chosen = [i for i in inp["branches"] if i < len(trajs)]  # batches are planned over planner.branches.num_branches
    if not chosen:
        return _empty(tmp, inp["window_steps"])
    cam = CameraParams(width=8, height=8, hfov_deg=90.0, near=0.05, far=100.0)  # metrics only; no rendering
    sim = Simulator(sc, inp["drone"], cam, inp["sim"])
    seed = seed_sequence(inp["seed"], "rollouts", inp["fanout"])
    with CASADI_LOCK:
        expert = MPCExpert(inp["expert"], inp["drone"])
        batch = randomized_rollouts([trajs[i] for i in chosen], chosen, sim, expert, inp["randomization"],
                                    RolloutParams(inp["window_steps"], inp["expert"].max_tracking_error), seed)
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
