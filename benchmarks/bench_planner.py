"""RRT* benchmark: build time, node count and best path cost, against OMPL's RRT* when installed.

    python -m benchmarks.bench_planner [--iterations 2500] [--repeats 3]

The world is a synthetic 12 m x 12 m room (walls, floor, ceiling, eight box obstacles as points).
"Best path cost" is the tree's cheapest path from a goal region (radius 0.5 m) in the far corner
to the root, which is what OMPL reports for the same start (our root) and goal region. OMPL runs
RRTstar with the same bounds, iterations, range (eta), rewire factor and radius (not k-nearest)
neighbourhoods, no goal bias, and a Python state-validity callback on the same cKDTree (its
motion checks sample states at the same resolution; ours are exact), so its timing includes
Python callbacks. OMPL is optional and never a dependency of the product.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import statistics
import time

import numpy as np
from scipy.spatial import cKDTree

from singer_core.planning import RRTStar, RRTStarParams, Tree

HALF, HEIGHT, ALT = 6.0, 3.0, -1.0
BOXES = (
    (2.0, 1.5, 0.6),
    (-2.5, -2.0, 0.8),
    (-1.5, 2.5, 0.5),
    (2.5, -2.5, 0.7),
    (4.0, 3.5, 0.5),
    (-4.0, 0.5, 0.6),
    (0.5, -4.2, 0.5),
    (-3.8, 4.0, 0.4),
)
CENTROID = np.array([2.0, 1.5, ALT])  # the first box is the queried object
LO, HI = np.array([-HALF, -HALF, -HEIGHT]), np.array([HALF, HALF, 0.0])
QUERY, QUERY_TOL = np.array([-HALF + 1.0, -HALF + 1.0]), 0.5


def synthetic_room(spacing: float = 0.1) -> np.ndarray:
    """[M, 3] points (world metres, z down): room walls, floor, ceiling and box obstacles."""
    zs = np.arange(-HEIGHT, 1e-9, 0.2)

    def ring(cx: float, cy: float, half: float) -> np.ndarray:
        s = np.arange(-half, half + 1e-9, spacing)
        sides = []
        for z in zs:
            for e in (-half, half):
                sides.append(np.column_stack([np.full_like(s, cx + e), cy + s, np.full_like(s, z)]))
                sides.append(np.column_stack([cx + s, np.full_like(s, cy + e), np.full_like(s, z)]))
        return np.concatenate(sides)

    g = np.arange(-HALF, HALF + 1e-9, 0.2)
    grid = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    slabs = [np.column_stack([grid, np.full(len(grid), z)]) for z in (0.0, -HEIGHT)]
    return np.concatenate([ring(0.0, 0.0, HALF), *slabs, *(ring(cx, cy, h) for cx, cy, h in BOXES)])


def best_cost(tree: Tree) -> float:
    """Cheapest tree cost among nodes inside the query goal region (inf if none)."""
    inside = np.linalg.norm(tree.nodes[:, :2] - QUERY, axis=1) <= QUERY_TOL
    return float(tree.cost[inside].min()) if inside.any() else float("inf")


def run_ours(params: RRTStarParams, points: np.ndarray, repeats: int) -> dict:
    times, nodes, costs, tree = [], [], [], None
    for seed in range(repeats):
        t0 = time.perf_counter()
        tree = RRTStar(params).build(points, LO, HI, CENTROID, np.random.default_rng(seed))
        times.append(time.perf_counter() - t0)
        nodes.append(tree.num_nodes)
        costs.append(best_cost(tree))
    return {
        "time": statistics.median(times),
        "nodes": statistics.median(nodes),
        "cost": statistics.median(costs),
        "root": tree.nodes[0, :2],
    }


def run_ompl(params: RRTStarParams, points: np.ndarray, root: np.ndarray, repeats: int) -> dict | str:
    """OMPL RRTstar on the same world, or a string saying why it could not run."""
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError as exc:  # optional: `pip install ompl` (wheels on PyPI from 1.7)
        return f"OMPL unavailable ({exc}); `pip install ompl` to compare"
    ou.setLogLevel(ou.LOG_WARN)
    band = points[np.abs(points[:, 2] - ALT) <= params.band_half_height, :2]
    kd, rho = cKDTree(band), params.rho
    times, nodes, costs = [], [], []
    ou.RNG.setSeed(1)  # once per process: OMPL refuses to reseed after sampling started
    for _ in range(repeats):
        space = ob.RealVectorStateSpace(2)
        bounds = ob.RealVectorBounds(2)
        for i in range(2):
            bounds.setLow(i, float(LO[i]))
            bounds.setHigh(i, float(HI[i]))
        space.setBounds(bounds)
        si = ob.SpaceInformation(space)
        si.setStateValidityChecker(lambda s: bool(kd.query((s[0], s[1]))[0] >= rho))
        si.setStateValidityCheckingResolution(params.edge_check / space.getMaximumExtent())
        si.setup()
        start, goal = space.allocState(), space.allocState()
        start[0], start[1] = float(root[0]), float(root[1])
        goal[0], goal[1] = float(QUERY[0]), float(QUERY[1])
        pdef = ob.ProblemDefinition(si)
        pdef.setStartAndGoalStates(start, goal, QUERY_TOL)
        pdef.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
        planner = og.RRTstar(si)
        planner.setRange(params.step)
        planner.setRewireFactor(params.gamma_scale)
        planner.setGoalBias(0.0)
        planner.setKNearest(False)
        planner.setProblemDefinition(pdef)
        planner.setup()
        ptc = ob.PlannerTerminationCondition(lambda p=planner: p.numIterations() >= params.iterations)
        t0 = time.perf_counter()
        planner.solve(ptc)
        times.append(time.perf_counter() - t0)
        data = ob.PlannerData(si)
        planner.getPlannerData(data)
        nodes.append(data.numVertices())
        costs.append(pdef.getSolutionPath().length() if pdef.hasExactSolution() else float("inf"))
        del data, ptc, planner, pdef, start, goal, si, space, bounds  # nanobind reports leaks at exit otherwise
    gc.collect()
    return {"time": statistics.median(times), "nodes": statistics.median(nodes), "cost": statistics.median(costs)}


def run(iterations: int = RRTStarParams().iterations, repeats: int = 3) -> dict:
    """Ours (defaults, and step_min=0 for OMPL-style steering) and OMPL on the same world, bounds and iterations.

    Shared by this script and `singer bench planner`: {"points", "iterations", "repeats", "ours", "ours_plain",
    "straight_bound_m", "ompl"}; "ompl" is a dict of figures or a string saying why OMPL could not run.
    """
    points = synthetic_room()
    default = dataclasses.replace(RRTStarParams(), iterations=iterations)
    plain = dataclasses.replace(default, step_min=0.0)  # OMPL-style steering, for a like-for-like comparison
    ours = run_ours(default, points, repeats)
    ours_plain = run_ours(plain, points, repeats)
    return {
        "points": len(points), "iterations": iterations, "repeats": repeats, "ours": ours, "ours_plain": ours_plain,
        "straight_bound_m": float(np.linalg.norm(QUERY - ours["root"])) - QUERY_TOL,
        "ompl": run_ompl(plain, points, ours_plain["root"], repeats),
    }  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=RRTStarParams().iterations)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    r = run(args.iterations, args.repeats)
    ours, ours_plain, ompl = r["ours"], r["ours_plain"], r["ompl"]
    print(
        f"world: {r['points']} points, room {2 * HALF:.0f} m x {2 * HALF:.0f} m, {len(BOXES)} boxes; "
        f"{args.iterations} iterations, median of {args.repeats} seeds"
    )
    print(f"{'planner':<34}{'build s':>9}{'nodes':>8}{'best cost m':>13}")
    print(f"{'singer RRT* (defaults)':<34}{ours['time']:>9.3f}{ours['nodes']:>8.0f}{ours['cost']:>13.3f}")
    print(
        f"{'singer RRT* (step_min=0)':<34}{ours_plain['time']:>9.3f}{ours_plain['nodes']:>8.0f}"
        f"{ours_plain['cost']:>13.3f}"
    )
    print(f"straight-line lower bound to the goal region: {r['straight_bound_m']:.3f} m")
    if isinstance(ompl, str):
        print(ompl)
        return
    print(f"{'OMPL RRTstar (Python validity cb)':<34}{ompl['time']:>9.3f}{ompl['nodes']:>8.0f}{ompl['cost']:>13.3f}")
    print(
        f"ratio singer(step_min=0) / OMPL: build time {ours_plain['time'] / ompl['time']:.2f}, "
        f"nodes {ours_plain['nodes'] / ompl['nodes']:.2f}, best cost {ours_plain['cost'] / ompl['cost']:.3f}"
    )


if __name__ == "__main__":
    main()
