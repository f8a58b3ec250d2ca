"""Planning stages: one time-inverted RRT* tree per (scene, query), then its branches shaped into trajectories."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from singer_core.dynamics import DroneParams
from singer_core.errors import SingerError
from singer_core.planning import RRTStar, RRTStarParams, TrajectoryParams, Tree, extract_branches, shape_trajectory
from singer_core.planning.trajectory import Trajectory
from tasks.scene import load_centroid, load_scene
from tasks.stage import Node, Stage, StageContext, drop, node


def stable_id(*parts: str) -> int:
    """A positive int32 id that depends only on the given names (stable across experiments and machines)."""
    return int(hashlib.sha256("|".join(parts).encode()).hexdigest()[:7], 16)


def seed_sequence(seed: int, stage: str, fanout: str) -> np.random.SeedSequence:
    """The seed of one stochastic stage instance: the config's seed and the instance's fan-out identity."""
    return np.random.SeedSequence(seed, spawn_key=(stable_id(stage, fanout),))


# --- tree (per scene x query) --------------------------------------------------------------------
def _tree_slice(inputs: dict) -> dict:
    return {**inputs, "planner": drop(inputs["planner"], "branches")}  # branch extraction is the next stage's


def _tree_body(ctx: StageContext, n: Node, tmp: Path) -> dict:
    inp = n.inputs
    sc = load_scene(ctx.input(n, "scene"))
    c, _ = load_centroid(ctx.input(n, "centroid"))
    rng = np.random.default_rng(seed_sequence(inp["seed"], "tree", inp["fanout"]))
    tree = RRTStar(inp["planner"]).build(sc.opaque_points(inp["collision_min_opacity"]), sc.bounds_min, sc.bounds_max,
                                         c, rng)
    tree.save(tmp / "tree.npz")
    return {"nodes": tree.num_nodes, "rewires": int(tree.rewires)}


TREE = Stage("tree", "RRT* tree", "1", "planning", "planner (without branches), sim.collision_min_opacity, seed, fan-out",
             {"scene": "scene", "centroid": "centroid"}, _tree_body, _tree_slice)


def tree_node(scene: Node, centroid: Node, planner: RRTStarParams, collision_min_opacity: float, seed: int,
              fanout: str) -> Node:
    """fanout: "scene|query", the identity that seeds this tree."""
    inputs = {"planner": planner, "collision_min_opacity": collision_min_opacity, "seed": seed, "fanout": fanout}
    return node(TREE, inputs, centroid.label, scene=scene, centroid=centroid)


# --- trajectories (per tree) ---------------------------------------------------------------------
TRAJ_FIELDS = ("t", "position", "velocity", "acceleration", "yaw", "quat", "collective_acc", "body_rates", "arc_length")


def _trajectories_body(ctx: StageContext, n: Node, tmp: Path) -> dict:
    inp = n.inputs
    sc = load_scene(ctx.input(n, "scene"))
    c, _ = load_centroid(ctx.input(n, "centroid"))
    tr = Tree.load(ctx.input(n, "tree") / "tree.npz")
    solid = cKDTree(sc.opaque_points(inp["collision_min_opacity"]))
    clearance = inp["drone"].radius + inp["trajectory"].clearance_margin
    trajs, dropped = [], 0
    for path in extract_branches(tr, inp["branches"]):
        traj = shape_trajectory(path, c, inp["trajectory"], inp["drone"])
        if solid.query(traj.position)[0].min() < clearance:
            dropped += 1  # the spline cut a corner the tree's straight edges did not
            continue
        trajs.append(traj)
    if not trajs:
        raise SingerError(
            f"no collision-free trajectory for tree {n.upstream['tree']} (all {dropped} shaped branches pass within "
            f"{clearance:.2f} m of the scene); lower trajectory.v_max or raise planner.rho"
        )
    arrays = {f"{f}_{i}": getattr(tr_, f) for i, tr_ in enumerate(trajs) for f in TRAJ_FIELDS}
    np.savez(tmp / "trajectories.npz", count=len(trajs), **arrays)
    return {"trajectories": len(trajs), "dropped_unsafe": dropped, "durations": [round(x.duration, 2) for x in trajs]}


TRAJECTORIES = Stage("trajectories", "branches + trajectories", "1", "planning",
                     "planner.branches, trajectory, drone, sim.collision_min_opacity",
                     {"scene": "scene", "centroid": "centroid", "tree": "tree"}, _trajectories_body)


def trajectories_node(scene: Node, centroid: Node, tree: Node, planner: RRTStarParams, trajectory: TrajectoryParams,
                      drone: DroneParams, collision_min_opacity: float) -> Node:
    inputs = {"branches": planner.branches, "trajectory": trajectory, "drone": drone,
              "collision_min_opacity": collision_min_opacity}
    return node(TRAJECTORIES, inputs, centroid.label, scene=scene, centroid=centroid, tree=tree)


def load_trajectories(folder: Path, drone: DroneParams) -> list[Trajectory]:
    with np.load(Path(folder) / "trajectories.npz") as z:
        return [Trajectory(**{f: z[f"{f}_{i}"] for f in TRAJ_FIELDS}, mass=drone.mass, k_th=drone.k_th)
                for i in range(int(z["count"]))]
