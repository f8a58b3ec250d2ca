"""Time-inverted, environment-spanning RRT* (SINGER, Algorithm 1).

One tree per (scene, query centroid). The root is a goal point on the circle of radius r1 around
the object's centroid, at the centroid's altitude; the tree grows outward from it in the
horizontal plane through the whole scene, so every leaf-to-root path is an approach to the
object. Obstacles are the opaque Gaussian means within an altitude band around the plane,
projected onto it, each surrounded by a forbidden bubble of radius rho (a drone-sized cylinder).

Collision checks are exact rather than "sampled and hoped": an edge is free if a clearance
certificate covers it (the obstacle-free discs around its two end nodes), otherwise its points at
the edge_check resolution are queried in one batched cKDTree call with the radius inflated to
sqrt(rho^2 + (s/2)^2) (no point within rho of the segment can hide between samples s apart), and
the few flagged edges are decided by exact point-to-segment distances.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from singer_core.errors import SingerError
from singer_core.planning.params import BranchParams, RRTStarParams  # noqa: F401 - their old home, still imported

DIM = 2  # planning is planar: z is fixed at the centroid's altitude
UNIT_BALL_2D = math.pi  # zeta_d, Lebesgue measure of the unit ball in R^2


class PlanningError(SingerError):
    """The planner cannot build a tree or extract branches for this scene and query."""


@dataclass
class Tree:
    """A built tree. Node 0 is the root (the goal point); every other node points to its parent.

    nodes: [n, 3] world metres, all on the planning plane (the centroid z clamped to planner.altitude)
    parent: [n] int64 index of each node's parent, -1 for the root
    cost: [n] path length (m) from each node to the root along the tree
    centroid: [3] the query object's centroid (world metres)
    goal_radius: r1 (m): the root lies on the circle of this radius around the centroid
    rewires: how many times RRT* rewired a node during the build (diagnostics)
    """

    nodes: np.ndarray
    parent: np.ndarray
    cost: np.ndarray
    centroid: np.ndarray
    goal_radius: float
    rewires: int = 0

    def __post_init__(self) -> None:
        n = self.nodes.shape[0]
        if self.nodes.shape != (n, 3) or n < 1:
            raise PlanningError(f"Tree.nodes must be [n >= 1, 3], got {self.nodes.shape}")
        if self.parent.shape != (n,) or self.cost.shape != (n,) or self.centroid.shape != (3,):
            raise PlanningError(
                f"Tree arrays disagree: nodes {self.nodes.shape}, parent {self.parent.shape}, "
                f"cost {self.cost.shape}, centroid {self.centroid.shape}"
            )
        if self.parent[0] != -1:
            raise PlanningError(f"Tree root (node 0) must have parent -1, got {self.parent[0]}")

    @property
    def root(self) -> int:
        return 0

    @property
    def num_nodes(self) -> int:
        return int(self.nodes.shape[0])

    def leaves(self) -> np.ndarray:
        """[L] indices of nodes without children (the root only if it is alone)."""
        has_child = np.zeros(self.num_nodes, dtype=bool)
        has_child[self.parent[1:]] = True
        return np.flatnonzero(~has_child)

    def path_to_root(self, i: int) -> np.ndarray:
        """[k] node indices from node i to the root (inclusive)."""
        path = [int(i)]
        while self.parent[path[-1]] >= 0:
            path.append(int(self.parent[path[-1]]))
            if len(path) > self.num_nodes:
                raise PlanningError(f"Tree has a parent cycle through node {i}")
        return np.asarray(path, dtype=np.int64)

    def edge_lengths(self) -> np.ndarray:
        """[n] length (m) of the edge from each node to its parent (0 for the root)."""
        out = np.zeros(self.num_nodes)
        out[1:] = np.linalg.norm(self.nodes[1:] - self.nodes[self.parent[1:]], axis=1)
        return out

    def save(self, path: str | Path) -> None:
        """Write an .npz (plain arrays, no pickles)."""
        np.savez(
            path,
            nodes=self.nodes,
            parent=self.parent,
            cost=self.cost,
            centroid=self.centroid,
            goal_radius=np.float64(self.goal_radius),
            rewires=np.int64(self.rewires),
        )

    @classmethod
    def load(cls, path: str | Path) -> Tree:
        with np.load(path, allow_pickle=False) as z:
            return cls(z["nodes"], z["parent"], z["cost"], z["centroid"], float(z["goal_radius"]), int(z["rewires"]))


class PlanarObstacles:
    """Obstacle points of an altitude band, projected onto the planning plane, with exact checks.

    points: [M, 3] world metres; altitude: plane z (m); only |z - altitude| <= band_half_height count.
    """

    def __init__(self, points: np.ndarray, altitude: float, band_half_height: float, rho: float) -> None:
        band = np.abs(points[:, 2] - altitude) <= band_half_height
        xy = np.ascontiguousarray(points[band, :2], dtype=np.float64)
        self.xy = xy if len(xy) else np.array([[1e9, 1e9]])  # far sentinel keeps queries well defined
        self.kd = cKDTree(self.xy)
        self.rho = rho

    def clearance(self, q: np.ndarray, cap: float = np.inf) -> np.ndarray:
        """q: [..., 2] -> [...] distance (m) to the nearest obstacle point, clipped at cap."""
        d, _ = self.kd.query(q, k=1, distance_upper_bound=cap)
        return np.minimum(d, cap)

    def segments_free(self, a: np.ndarray, b: np.ndarray, resolution: float) -> np.ndarray:
        """a, b: [K, 2] segment ends -> [K] bool, True where no point is within rho of the segment."""
        k = len(a)
        free = np.ones(k, dtype=bool)
        if k == 0:
            return free
        lengths = np.linalg.norm(b - a, axis=1)
        m = np.maximum(np.ceil(lengths / resolution), 1).astype(np.int64) + 1  # samples per segment, ends included
        spacing = lengths / (m - 1)
        seg = np.repeat(np.arange(k), m)
        first = np.cumsum(m) - m
        t = (np.arange(seg.size) - first[seg]) / (m[seg] - 1)
        pts = a[seg] + t[:, None] * (b[seg] - a[seg])
        inflated = np.sqrt(self.rho**2 + (spacing / 2.0) ** 2)
        d, _ = self.kd.query(pts, k=1, distance_upper_bound=float(inflated.max()))
        hit = d < self.rho  # a sample on the segment is itself inside a bubble: certainly blocked
        free[seg[hit]] = False
        flagged = (d < inflated[seg]) & free[seg]  # only near misses need the exact distance
        for s in np.unique(seg[flagged]):
            near = self.kd.query_ball_point(pts[seg == s], r=float(inflated[s]))
            idx = np.unique(np.concatenate([np.asarray(n, dtype=np.int64) for n in near]))
            free[s] = point_segment_distance(self.xy[idx], a[s], b[s]).min() >= self.rho
        return free


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """p: [M, D], a, b: [D] -> [M] Euclidean distance from each point to segment ab."""
    ab = b - a
    denom = float(ab @ ab)
    t = np.zeros(len(p)) if denom == 0.0 else np.clip((p - a) @ ab / denom, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


class RRTStar:
    """Builds one environment-spanning RRT* tree rooted in the goal region of a query centroid."""

    def __init__(self, params: RRTStarParams) -> None:
        self.params = params

    # --- public ---------------------------------------------------------------------------------
    def build(
        self,
        points: np.ndarray,
        bounds_min: np.ndarray,
        bounds_max: np.ndarray,
        centroid: np.ndarray,
        rng: np.random.Generator,
    ) -> Tree:
        """points: [M, 3] opaque Gaussian means (world m); bounds_min/max: [3] navigable box (world m);
        centroid: [3] query object centroid (world m); rng: seeded generator. Returns the tree."""
        p = self.params
        points, lo, hi, centroid = _validate_inputs(points, bounds_min, bounds_max, centroid)
        z = self.flight_z(float(centroid[2]), float(bounds_min[2]), float(bounds_max[2]))
        obstacles = PlanarObstacles(points, z, p.band_half_height, p.rho)
        c_xy = centroid[:2]
        mu_free = self._free_area(obstacles, lo, hi, c_xy, z)
        root, r1 = self._choose_root(obstacles, lo, hi, c_xy)
        gamma = p.gamma_scale * 2.0 * (1.0 + 1.0 / DIM) ** (1.0 / DIM) * (mu_free / UNIT_BALL_2D) ** (1.0 / DIM)
        xy, parent, cost, rewires = self._grow(obstacles, lo, hi, c_xy, root, gamma, rng)
        if len(xy) < 2:
            raise PlanningError(
                f"planner: the tree around centroid {np.round(centroid, 2).tolist()} could not grow past its root "
                f"in {p.iterations} iterations (the root is boxed in); raise planner.iterations, lower planner.rho "
                "or widen the scene bounds"
            )
        nodes = np.column_stack([xy, np.full(len(xy), z)])
        return Tree(nodes, parent, cost, centroid.copy(), r1, rewires)

    def flight_z(self, centroid_z: float, z_min: float, z_max: float) -> float:
        """The planning plane: the centroid's altitude clamped to planner.altitude (heights above
        z = 0, world z down) and into the bounds, so a low object (a chair seat at 0.5 m) is
        approached at a height where the floor does not fill the obstacle band."""
        lo_h, hi_h = self.params.altitude
        return float(np.clip(-np.clip(-centroid_z, lo_h, hi_h), z_min, z_max))

    # --- steps ----------------------------------------------------------------------------------
    def _free_area(self, obstacles: PlanarObstacles, lo: np.ndarray, hi: np.ndarray, c_xy: np.ndarray,
                   z: float = float("nan")) -> float:
        """Free area (m^2) of the bounds, measured on a grid; raises (naming the plane's height) if there is none."""
        p = self.params
        extent = hi - lo
        res = max(p.free_space_resolution, math.sqrt(extent[0] * extent[1] / 250_000.0))
        gx = np.arange(lo[0] + res / 2, hi[0], res)
        gy = np.arange(lo[1] + res / 2, hi[1], res)
        grid = np.stack(np.meshgrid(gx, gy, indexing="ij"), axis=-1).reshape(-1, 2)
        free = (obstacles.clearance(grid, cap=p.rho) >= p.rho) & (
            np.linalg.norm(grid - c_xy, axis=1) >= p.object_exclusion
        )
        frac = float(free.mean()) if len(grid) else 0.0
        if frac == 0.0:
            raise PlanningError(
                f"planner: no free space in bounds x[{lo[0]:.2f}, {hi[0]:.2f}] y[{lo[1]:.2f}, {hi[1]:.2f}] on the plane "
                f"{-z:.2f} m above the floor (planner.altitude={list(p.altitude)}, clamped into the bounds) in a band "
                f"+-{p.band_half_height} m with rho={p.rho} m; widen the scene bounds, set planner.altitude inside them, "
                "lower planner.rho or planner.band_half_height"
            )
        return frac * float(extent[0] * extent[1])

    def _choose_root(self, obstacles: PlanarObstacles, lo: np.ndarray, hi: np.ndarray,
                     c_xy: np.ndarray) -> tuple[np.ndarray, float]:
        """The goal point and its distance r from the centroid: a clear point on the r1 circle facing the most open
        part of the scene. When the object itself covers that circle (a fountain 1.5 m in radius, a box: the
        centroid lies inside the object) the circle widens in max(goal_clearance, rho) steps, up to 2 r1, until a
        clear point is on it, so the goal region starts at the object's surface; objects that leave the r1 circle
        clear are unaffected, and a centroid boxed in by clutter beyond 2 r1 still raises."""
        p = self.params
        k = p.goal_candidates
        theta = 2.0 * np.pi * np.arange(k) / k
        u = np.column_stack([np.cos(theta), np.sin(theta)])  # outward directions
        need = max(p.goal_clearance, p.rho)
        r1, r_max = p.goal_radius, 2.0 * p.goal_radius
        while True:
            cand = c_xy + r1 * u
            inside = np.all((cand >= lo) & (cand <= hi), axis=1)
            clear = obstacles.clearance(cand)
            valid = inside & (clear >= need)
            if valid.any() or r1 + need > r_max + 1e-9 or not inside.any():
                break
            r1 += need
        if not valid.any():
            raise PlanningError(
                f"planner: no goal point on the r1={p.goal_radius} m circle (widened up to {r1:.2f} m) around centroid "
                f"{np.round(c_xy, 2).tolist()} is inside the bounds and >= {need} m clear of obstacles (the object "
                "is enclosed); change planner.goal_radius (r1), planner.goal_clearance (r2) / rho, or the scene bounds"
            )
        # free run behind each candidate (away from the object), sampled at edge_check
        s = np.arange(1, int(np.ceil(p.goal_lookahead / p.edge_check)) + 1) * p.edge_check
        ray = cand[:, None, :] + s[None, :, None] * u[:, None, :]
        ok = np.all((ray >= lo) & (ray <= hi), axis=-1) & (obstacles.clearance(ray, cap=p.rho) >= p.rho)
        blocked = ~ok
        run = np.where(blocked.any(axis=1), s[np.argmax(blocked, axis=1)] - p.edge_check, s[-1])
        run = np.where(valid, run, 0.0)
        w = max(1, k // 24)  # +-15 degrees: prefer the middle of an open arc
        smooth = np.mean([np.roll(run, j) for j in range(-w, w + 1)], axis=0)
        score = np.where(valid, smooth + 1e-3 * np.minimum(clear, p.goal_lookahead), -np.inf)
        return cand[int(np.argmax(score))], r1

    def _grow(
        self,
        obstacles: PlanarObstacles,
        lo: np.ndarray,
        hi: np.ndarray,
        c_xy: np.ndarray,
        root: np.ndarray,
        gamma: float,
        rng: np.random.Generator,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """The RRT* loop: sample, steer, choose parent, rewire, propagate costs."""
        p = self.params
        cap = p.rho + 2.0 * max(p.step, p.radius_max)  # clearances beyond this never matter
        n_max = p.iterations + 1
        xy = np.empty((n_max, 2))
        parent = np.full(n_max, -1, dtype=np.int64)
        cost = np.zeros(n_max)
        elen = np.zeros(n_max)  # length of the edge to the parent
        clear = np.zeros(n_max)  # clearance of each node, for the edge certificate
        children: list[list[int]] = [[] for _ in range(n_max)]
        xy[0], clear[0] = root, float(obstacles.clearance(root, cap))
        n, rewires = 1, 0
        samples = rng.uniform(lo, hi, size=(p.iterations, 2))
        (x_lo, y_lo), (x_hi, y_hi), (cx, cy) = lo.tolist(), hi.tolist(), c_xy.tolist()

        for x_rand in samples:
            d_rand = np.einsum("ij,ij->i", xy[:n] - x_rand, xy[:n] - x_rand)
            i_near = int(np.argmin(d_rand))
            length = math.sqrt(d_rand[i_near])
            if length < 1e-9:
                continue
            x_new = xy[i_near] + (x_rand - xy[i_near]) * (min(max(length, p.step_min), p.step) / length)
            x, y = x_new.tolist()
            d_obj = math.hypot(x - cx, y - cy)
            if not (x_lo <= x <= x_hi and y_lo <= y <= y_hi) or d_obj < p.object_exclusion:
                continue
            c_new = min(float(obstacles.kd.query(x_new)[0]), cap)
            if c_new < p.rho:
                continue
            dist = np.sqrt(np.einsum("ij,ij->i", xy[:n] - x_new, xy[:n] - x_new))
            if dist.min() < 1e-9:
                continue
            radius = min(p.radius_max, gamma * math.sqrt(math.log(n) / n))
            near = np.flatnonzero(dist <= radius)
            if i_near not in near:
                near = np.append(near, i_near)
            free = self._edges_free(obstacles, x_new, c_new, xy[near], clear[near], dist[near], c_xy, d_obj)
            if not free[near == i_near][0]:
                continue  # standard RRT*: the steered edge itself must be free
            total = np.where(free, cost[near] + dist[near], np.inf)
            best = int(near[np.argmin(total)])
            xy[n], parent[n], elen[n], clear[n] = x_new, best, dist[best], c_new
            cost[n] = cost[best] + elen[n]
            children[best].append(n)
            better = free & (cost[n] + dist[near] < cost[near] - 1e-12)
            for j in near[better].tolist():  # rewire through the new node; costs re-read as they change
                if cost[n] + dist[j] < cost[j] - 1e-12:
                    children[parent[j]].remove(j)
                    parent[j], elen[j] = n, dist[j]
                    children[n].append(j)
                    _propagate(int(j), parent, cost, elen, children)
                    rewires += 1
            n += 1
        return xy[:n].copy(), parent[:n].copy(), cost[:n].copy(), rewires

    def _edges_free(
        self,
        obstacles: PlanarObstacles,
        x_new: np.ndarray,
        c_new: float,
        ends: np.ndarray,
        c_ends: np.ndarray,
        lengths: np.ndarray,
        c_xy: np.ndarray,
        d_obj: float,
    ) -> np.ndarray:
        """[K] bool: edge x_new -> ends[k] is free of obstacles and of the object exclusion disc
        (d_obj: distance from x_new to the centroid, m)."""
        p = self.params
        # certificate: the discs of radius (clearance - rho) around both ends cover the edge
        free = (c_new - p.rho) + (c_ends - p.rho) >= lengths
        todo = np.flatnonzero(~free)
        if len(todo):
            a = np.broadcast_to(x_new, (len(todo), 2))
            free[todo] = obstacles.segments_free(a, ends[todo], p.edge_check)
        if p.object_exclusion > 0.0 and d_obj - float(lengths.max()) < p.object_exclusion:
            ab = ends - x_new
            t = np.clip((ab @ (c_xy - x_new)) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0.0, 1.0)
            free &= np.linalg.norm(x_new + t[:, None] * ab - c_xy, axis=1) >= p.object_exclusion
        return free


def _propagate(j: int, parent: np.ndarray, cost: np.ndarray, elen: np.ndarray, children: list[list[int]]) -> None:
    """Re-derive cost of node j and all its descendants from their parents (exact, no drift)."""
    cost[j] = cost[parent[j]] + elen[j]
    stack = list(children[j])
    while stack:
        k = stack.pop()
        cost[k] = cost[parent[k]] + elen[k]
        stack.extend(children[k])


def _validate_inputs(points, bounds_min, bounds_max, centroid) -> tuple[np.ndarray, ...]:
    points = np.asarray(points, dtype=np.float64)
    lo3 = np.asarray(bounds_min, dtype=np.float64).reshape(-1)
    hi3 = np.asarray(bounds_max, dtype=np.float64).reshape(-1)
    centroid = np.asarray(centroid, dtype=np.float64).reshape(-1)
    if points.ndim != 2 or points.shape[1] != 3:
        raise PlanningError(f"planner: points must be [M, 3] world metres, got shape {points.shape}")
    if not np.isfinite(points).all():
        raise PlanningError("planner: points contain NaN or Inf; filter the scene's opaque points first")
    if lo3.shape != (3,) or hi3.shape != (3,) or centroid.shape != (3,):
        raise PlanningError(
            f"planner: bounds_min, bounds_max and centroid must be [3], got {lo3.shape}, {hi3.shape}, {centroid.shape}"
        )
    if not (np.isfinite(lo3).all() and np.isfinite(hi3).all() and np.isfinite(centroid).all()):
        raise PlanningError("planner: bounds and centroid must be finite")
    if not np.all(hi3[:2] > lo3[:2]):
        raise PlanningError(f"planner: scene bounds are empty in x/y: min {lo3.tolist()}, max {hi3.tolist()}")
    # An object may lie below the navigable bounds (a ball on the floor: the bounds keep the drone off the floor);
    # the planning plane is clamped into them anyway (flight_z). Above the bounds or under the floor it is nonsense.
    if not lo3[2] <= centroid[2] <= max(hi3[2], 0.0):
        raise PlanningError(
            f"planner: centroid altitude z={centroid[2]:.2f} is outside the scene bounds z[{lo3[2]:.2f}, {hi3[2]:.2f}] "
            "and the floor (z = 0) below them (z points down); check the query's centroid or the scene bounds"
        )
    return points, lo3[:2].copy(), hi3[:2].copy(), centroid
