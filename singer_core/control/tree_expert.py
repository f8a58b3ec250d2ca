"""Tree expert: the privileged MPC flying the time-inverted RRT* tree from any state.

The tree is rooted in the goal region of the queried object and spans the scene, so every state has
a way home: from the drone's position take the `candidates` nearest tree nodes and their edges to
their parents, and join the tree at the nearest edge whose head a straight segment from the drone
reaches with `link_clearance` from the scene's solid Gaussians (the head: the edge's parent if the
drone is already alongside the edge, else its node; so the nearest node, unless the drone has passed
it on its way to the node's parent). The head's branch to the root, prefixed by the drone's position
(waypoints closer than `waypoint_tolerance` merged, as branches are), is shaped into a reference that
leaves the drone's position at the drone's velocity (`shape_trajectory(..., v0=)`), and the MPC tracks
it with the drone's true θ = (mass, k_th). A fast drone cannot turn on the spot: where joining the tree
right beside it would make the reference start much slower than the drone flies (a curve too tight for
its speed, so the MPC would slam the brakes), the tree is joined from its lead point instead, where it
will be `lead_time_s` later flying straight on, through that point.
Within `hold_radius` of the root the reference is a hover at the root, looking at the object.

Two uses, one procedure:
- `TreeExpert.step`: closed loop (the evaluation's `expert` rung); the reference is kept between
  steps and re-planned every `replan_period_s` or when the drone strays `replan_error` from it;
- `TreeExpert.relabel`: DAgger labels, the expert's command for each of many visited states, each
  from a fresh plan and a cold MPC solve, so a label depends on the state alone (node search and
  link checks batched over the states).

A reference that cannot be shaped from the drone's velocity, or whose spline passes closer than
drone.radius + trajectory.clearance_margin to the scene, falls back to one shaped from rest, then to a
hover where the drone is; fallbacks are counted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from singer_core.control.mpc import MPCExpert, MPCState, SolveInfo
from singer_core.control.params import TreeExpertParams
from singer_core.errors import SingerError
from singer_core.planning.branches import dedup_waypoints
from singer_core.planning.rrt_star import Tree
from singer_core.planning.trajectory import Trajectory, TrajectoryError, TrajectoryParams, hold_trajectory, shape_trajectory

__all__ = ["ExpertMap", "RelabelResult", "TreeExpert", "TreeExpertError", "TreeExpertParams", "TreeExpertState"]

Array = np.ndarray


class TreeExpertError(SingerError):
    """The tree expert was called with inputs it cannot use (shapes, an empty scene)."""


@dataclass(frozen=True)
class ExpertMap:
    """What the expert knows of one (scene, query): the tree (its centroid is the object's) and the
    scene's solid points. nodes: cKDTree over tree.nodes; solid: cKDTree over [M, 3] world m."""

    tree: Tree
    nodes: cKDTree
    solid: cKDTree

    @classmethod
    def build(cls, tree: Tree, solid_points: Array) -> ExpertMap:
        """tree: the query's RRT* tree; solid_points: [M, 3] the scene's opaque Gaussian means
        (scene.opaque_points(sim.collision_min_opacity), as the simulator's collision check)."""
        pts = np.asarray(solid_points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
            raise TreeExpertError(f"ExpertMap: solid_points must be a non-empty [M, 3] array, got {pts.shape}")
        return cls(tree, cKDTree(tree.nodes), cKDTree(pts))


@dataclass(frozen=True)
class TreeExpertState:
    """Closed-loop state of one drone: the MPC's, the reference being tracked (None before the first
    plan), k: control steps since it was planned, plans and fallbacks: counters over the flight."""

    mpc: MPCState
    reference: Trajectory | None = None
    k: int = 0
    plans: int = 0
    fallbacks: int = 0


@dataclass(frozen=True)
class RelabelResult:
    """actions: [M, 4] the expert's command per state; nodes: [M] the tree node each plan went through;
    success: [M] the MPC solve succeeded (else its fallback input); fallbacks: [M] the reference was not
    the one shaped from the state's velocity (see the module docstring)."""

    actions: Array
    nodes: Array
    success: Array
    fallbacks: Array


class TreeExpert:
    """Nearest node -> branch -> reference -> privileged MPC. Holds only what is fixed: the parameters
    and the built MPC (one per thread, as MPCExpert)."""

    def __init__(self, params: TreeExpertParams, mpc: MPCExpert, trajectory: TrajectoryParams) -> None:
        self.params, self.mpc, self.trajectory, self.drone = params, mpc, trajectory, mpc.drone
        self.replan_steps = int(round(params.replan_period_s * self.drone.control_hz))

    # --- planning --------------------------------------------------------------------------------------
    def choose_nodes(self, emap: ExpertMap, positions: Array) -> Array:
        """positions: [M, 3] world m -> [M] the tree node each drone heads for first, batched.

        Of the edges (node -> parent) of the `candidates` nodes nearest the drone, the nearest edge that a
        straight segment from the drone to its head reaches (the module docstring); the head is the edge's
        parent if the drone is already alongside the edge (past its node), else its node. So the expert
        joins the tree where it is closest and follows it from there, never back to a node it has passed
        and never cutting across to a branch farther away. With no reachable edge, the nearest anyway.
        """
        p = np.atleast_2d(np.asarray(positions, dtype=np.float64))
        tree = emap.tree
        k = min(self.params.candidates, tree.num_nodes)
        idx = emap.nodes.query(p, k=k)[1].reshape(len(p), k)
        parent = tree.parent[idx]
        a = tree.nodes[idx]
        b = np.where((parent >= 0)[..., None], tree.nodes[np.maximum(parent, 0)], a)
        ab = b - a
        den = np.einsum("mkd,mkd->mk", ab, ab)
        t = np.clip(np.einsum("mkd,mkd->mk", p[:, None] - a, ab) / np.maximum(den, 1e-12), 0.0, 1.0)
        t = np.where(den > 0, t, 0.0)
        gap = np.linalg.norm(p[:, None] - (a + t[..., None] * ab), axis=-1)
        head = np.where(t > 0, parent, idx)
        free = self._links_free(emap, p, head)
        score = gap + 1e-9 * tree.cost[head]  # ties (a node shared by several edges): the cheaper way home
        best = np.where(free, score, np.inf)
        best = np.where(free.any(axis=1, keepdims=True), best, score)
        return head[np.arange(len(p)), np.argmin(best, axis=1)]

    def _links_free(self, emap: ExpertMap, p: Array, idx: Array) -> Array:
        """[M, k] bool: the segment p[m] -> node idx[m, j] keeps link_clearance from the solid points."""
        m, k = idx.shape
        return self._segments_free(emap, np.repeat(p, k, axis=0), emap.tree.nodes[idx.ravel()]).reshape(m, k)

    def _segments_free(self, emap: ExpertMap, a: Array, b: Array) -> Array:
        """a, b: [S, 3] -> [S] bool: the segment a -> b keeps link_clearance from the solid points (batched)."""
        clear = self.params.link_clearance
        if clear <= 0 or len(a) == 0:
            return np.ones(len(a), bool)
        length = np.linalg.norm(b - a, axis=1)
        samples = np.maximum(np.ceil(length / self.params.link_check), 1).astype(np.int64) + 1
        seg = np.repeat(np.arange(len(a)), samples)
        first = np.cumsum(samples) - samples
        t = (np.arange(seg.size) - first[seg]) / (samples[seg] - 1)
        pts = a[seg] + t[:, None] * (b[seg] - a[seg])
        d, _ = emap.solid.query(pts, distance_upper_bound=clear)
        blocked = np.zeros(len(a), bool)
        blocked[seg[d < clear]] = True
        return ~blocked

    def lead_points(self, emap: ExpertMap, states: Array) -> tuple[Array, Array]:
        """states: [M, 10] -> (anchors [M, 3], led [M] bool): where each drone joins the tree from, its lead
        waypoint p + v lead_time_s if that is at least waypoint_tolerance ahead and the segment is free, else p."""
        x = np.atleast_2d(np.asarray(states, dtype=np.float64))
        p, lead = x[:, :3], x[:, :3] + x[:, 3:6] * self.params.lead_time_s
        led = np.linalg.norm(lead - p, axis=1) >= max(self.params.waypoint_tolerance, 1e-6)
        led[led] = self._segments_free(emap, p[led], lead[led])
        return np.where(led[:, None], lead, p), led

    def reference(self, emap: ExpertMap, x: Array, node: int | None = None, lead: Array | None = None,
                  lead_node: int | None = None) -> tuple[Trajectory, bool]:
        """The reference from state x [10] via `node` (default: `choose_nodes`) to the root, and whether it
        fell back (not shaped from x's velocity). lead [3], lead_node: the lead point and the node chosen from
        it (default: `lead_points`, `choose_nodes`; lead None: none), tried when the direct reference would
        start slower than lead_speed_ratio x the drone's speed (a turn too tight to make at that speed)."""
        x = np.asarray(x, dtype=np.float64)
        tree, drone, tol = emap.tree, self.drone, self.params.waypoint_tolerance
        root = tree.nodes[tree.root]
        if np.linalg.norm(x[:3] - root) <= self.params.hold_radius:
            return self._hold(root, tree.centroid), False
        if node is None:
            node = int(self.choose_nodes(emap, x[None, :3])[0])
            anchor, led = self.lead_points(emap, x[None])
            lead = anchor[0] if led[0] else None
            lead_node = int(self.choose_nodes(emap, anchor)[0]) if led[0] else None
        direct = dedup_waypoints(np.vstack([x[:3], tree.nodes[tree.path_to_root(node)]]), tol)
        best = self._shape(emap, direct, x[3:6])
        speed = float(np.linalg.norm(x[3:6]))
        slow = best is None or np.linalg.norm(best.velocity[0]) < self.params.lead_speed_ratio * speed
        if slow and lead is not None and lead_node is not None:
            path = dedup_waypoints(np.vstack([x[:3], lead, tree.nodes[tree.path_to_root(lead_node)]]), tol)
            led_traj = self._shape(emap, path, x[3:6])
            if led_traj is not None and (best is None or np.linalg.norm(led_traj.velocity[0]) > np.linalg.norm(best.velocity[0])):
                best = led_traj
        if best is not None:
            return best, False
        try:  # from rest along the branch: the MPC brakes first
            return shape_trajectory(direct, tree.centroid, self.trajectory, drone), True
        except TrajectoryError:
            return self._hold(x[:3], tree.centroid), True

    def _shape(self, emap: ExpertMap, path: Array, v0: Array) -> Trajectory | None:
        """path shaped from velocity v0, or None if it cannot be or passes too close to the scene."""
        try:
            traj = shape_trajectory(path, emap.tree.centroid, self.trajectory, self.drone, v0=v0)
        except TrajectoryError:
            return None
        need = self.drone.radius + self.trajectory.clearance_margin
        # only whether some point comes closer than `need`: the bounded query prunes the k-d tree (~7x faster)
        near = emap.solid.query(traj.position, distance_upper_bound=need)[0]
        return traj if not np.any(near < need) else None

    def _hold(self, position: Array, centroid: Array) -> Trajectory:
        return hold_trajectory(position, centroid, self.drone, self.mpc.horizon * self.drone.dt)

    # --- closed loop -----------------------------------------------------------------------------------
    def initialize_state(self) -> TreeExpertState:
        """A drone with no plan yet and a cold MPC."""
        return TreeExpertState(self.mpc.initialize_state())

    def step(self, emap: ExpertMap, state: TreeExpertState, x: Array, theta: Array) -> tuple[TreeExpertState, Array,
                                                                                                SolveInfo]:
        """One control step of one drone: x [10] true state, theta [2] its (mass kg, k_th N).
        Returns the new state, u [4] and the MPC's SolveInfo."""
        x = np.asarray(x, dtype=np.float64)
        ref, k = state.reference, state.k
        plans, fallbacks = state.plans, state.fallbacks
        due = ref is None or (self.replan_steps > 0 and k >= self.replan_steps)
        if not due:
            due = bool(np.linalg.norm(x[:3] - ref.position[min(k, len(ref.t) - 1)]) > self.params.replan_error)
        if due:
            ref, fell = self.reference(emap, x)
            k, plans, fallbacks = 0, plans + 1, fallbacks + int(fell)
        x_ref, u_ref = ref.window(k, self.mpc.horizon, theta)
        mpc_state, u, info = self.mpc.solve(state.mpc, x, x_ref, u_ref, theta)
        return TreeExpertState(mpc_state, ref, k + 1, plans, fallbacks), u, info

    # --- DAgger labels ---------------------------------------------------------------------------------
    def relabel(self, emap: ExpertMap, states: Array, theta: Array) -> RelabelResult:
        """The expert's command for each visited state. states: [M, 10] world [p, v, q]; theta: [M, 2]
        (or [2] for all) the drone's true (mass kg, k_th N). Each label comes from its own plan and a
        cold MPC solve: the same state always gets the same label, whatever was flown before it."""
        x = np.atleast_2d(np.asarray(states, dtype=np.float64))
        if x.ndim != 2 or x.shape[1] != 10:
            raise TreeExpertError(f"TreeExpert.relabel: states must be [M, 10], got {list(x.shape)}")
        th = np.broadcast_to(np.asarray(theta, dtype=np.float64), (len(x), 2))
        m = len(x)
        actions, success, fallbacks = np.empty((m, 4)), np.zeros(m, bool), np.zeros(m, bool)
        nodes = self.choose_nodes(emap, x[:, :3]) if m else np.zeros(0, np.int64)
        anchors, led = self.lead_points(emap, x) if m else (np.zeros((0, 3)), np.zeros(0, bool))
        lead_nodes = self.choose_nodes(emap, anchors) if m else np.zeros(0, np.int64)
        for i in range(m):
            ref, fallbacks[i] = self.reference(emap, x[i], int(nodes[i]), anchors[i] if led[i] else None,
                                               int(lead_nodes[i]))
            x_ref, u_ref = ref.window(0, self.mpc.horizon, th[i])
            _, actions[i], info = self.mpc.solve(self.mpc.initialize_state(), x[i], x_ref, u_ref, th[i])
            success[i] = info.success
        return RelabelResult(actions, np.asarray(nodes, np.int64), success, fallbacks)
