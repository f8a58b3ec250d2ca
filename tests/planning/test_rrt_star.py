"""RRT* invariants on synthetic rooms: collision-free edges, exact costs, goal region, determinism."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from omegaconf import OmegaConf

from singer_core.errors import ConfigError, SingerError
from singer_core.planning import PlanningError, RRTStar, RRTStarParams, Tree
from singer_core.planning.rrt_star import PlanarObstacles, point_segment_distance
from tests.configs import load_group

HALF = 4.0  # room half-width (m); the room is x, y in [-HALF, HALF], z in [-HEIGHT, 0] (z down)
HEIGHT = 2.6
ALT = -1.0
BOXES = ((1.5, 1.2, 0.5), (-2.0, -1.5, 0.6), (-1.2, 2.0, 0.4), (2.0, -2.0, 0.5))  # (cx, cy, half-size)
CENTROID = np.array([1.5, 1.2, ALT])  # centre of the first box: the queried object
LO, HI = np.array([-HALF, -HALF, -HEIGHT]), np.array([HALF, HALF, 0.0])
PARAMS = RRTStarParams(iterations=1200)


def square_ring(cx: float, cy: float, half: float, spacing: float, zs: np.ndarray) -> np.ndarray:
    """Points on the four vertical walls of an axis-aligned square prism: [K, 3]."""
    s = np.arange(-half, half + 1e-9, spacing)
    out = []
    for z in zs:
        for e in (-half, half):
            out.append(np.column_stack([np.full_like(s, cx + e), cy + s, np.full_like(s, z)]))
            out.append(np.column_stack([cx + s, np.full_like(s, cy + e), np.full_like(s, z)]))
    return np.concatenate(out)


def room_points(boxes=BOXES, spacing: float = 0.1) -> np.ndarray:
    """A square room (walls, floor at z=0, ceiling at z=-HEIGHT) with box obstacles: [M, 3] metres."""
    zs = np.arange(-HEIGHT, 1e-9, 0.2)
    parts = [square_ring(0.0, 0.0, HALF, spacing, zs)]
    g = np.arange(-HALF, HALF + 1e-9, 0.2)
    grid = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    parts += [np.column_stack([grid, np.zeros(len(grid))]), np.column_stack([grid, np.full(len(grid), -HEIGHT)])]
    parts += [square_ring(cx, cy, h, spacing, zs) for cx, cy, h in boxes]
    return np.concatenate(parts)


def band_xy(points: np.ndarray, params: RRTStarParams, alt: float = ALT) -> np.ndarray:
    return points[np.abs(points[:, 2] - alt) <= params.band_half_height, :2]


def min_edge_clearance_2d(tree: Tree, obstacles_xy: np.ndarray) -> np.ndarray:
    """[n-1] exact distance from each edge to the nearest obstacle point (independent of the planner)."""
    child = np.arange(1, tree.num_nodes)
    a, b = tree.nodes[child, :2], tree.nodes[tree.parent[child], :2]
    out = np.empty(len(child))
    for i in range(len(child)):
        out[i] = point_segment_distance(obstacles_xy, a[i], b[i]).min()
    return out


@pytest.fixture(scope="module")
def world() -> np.ndarray:
    return room_points()


@pytest.fixture(scope="module")
def tree(world) -> Tree:
    return RRTStar(PARAMS).build(world, LO, HI, CENTROID, np.random.default_rng(0))


# --- parameters ---------------------------------------------------------------------------------
def test_yaml_loads_into_params_and_matches_defaults():
    params = load_group(RRTStarParams, "planner/rrt_star")
    cfg = OmegaConf.merge(OmegaConf.structured(RRTStarParams), OmegaConf.load("conf/planner/rrt_star.yaml"))
    assert isinstance(params, RRTStarParams)
    assert params == RRTStarParams()
    # the nested branches section takes overrides too (a frozen nested dataclass would be read-only)
    cfg = OmegaConf.merge(cfg, {"branches": {"num_branches": 7}, "rho": 0.5})
    params = OmegaConf.to_object(cfg)
    assert params.branches.num_branches == 7 and params.rho == 0.5
    with pytest.raises(dataclasses.FrozenInstanceError):
        params.branches.num_branches = 3


@pytest.mark.parametrize(
    "change, key",
    [
        ({"rho": -1.0}, "planner.rho"),
        ({"iterations": 0}, "planner.iterations"),
        ({"step_min": 2.0}, "planner.step_min"),
        ({"object_exclusion": 3.0}, "planner.object_exclusion"),
        ({"edge_check": 0.0}, "planner.edge_check"),
    ],
)
def test_bad_params_name_their_key(change, key):
    with pytest.raises(ConfigError, match=key):
        dataclasses.replace(RRTStarParams(), **change)


# --- exact collision checks agree with a brute-force reference ---------------------------------
def test_segments_free_matches_brute_force_exact_distance(world):
    obstacles = PlanarObstacles(world, ALT, PARAMS.band_half_height, PARAMS.rho)
    rng = np.random.default_rng(5)
    a = rng.uniform(-HALF, HALF, (1500, 2))
    b = a + rng.normal(0.0, 0.6, (1500, 2))
    fast = obstacles.segments_free(a, b, PARAMS.edge_check)
    ref = np.array([point_segment_distance(obstacles.xy, a[i], b[i]).min() >= PARAMS.rho for i in range(len(a))])
    assert 0.2 < fast.mean() < 0.8  # both outcomes are exercised
    np.testing.assert_array_equal(fast, ref)


# --- tree invariants ----------------------------------------------------------------------------
def test_tree_structure_and_spread(tree):
    n = tree.num_nodes
    assert n > 300 and tree.parent[0] == -1 and np.all(tree.parent[1:] >= 0) and np.all(tree.parent < n)
    for i in range(n):  # every node reaches the root (no cycles)
        assert tree.path_to_root(i)[-1] == 0
    assert np.all(tree.nodes[:, 2] == ALT)
    assert np.all(tree.nodes[:, :2] >= LO[:2]) and np.all(tree.nodes[:, :2] <= HI[:2])
    # environment spanning: the tree reaches every quadrant and most of the free extent
    lo_reach, hi_reach = tree.nodes[:, :2].min(0), tree.nodes[:, :2].max(0)
    assert np.all(lo_reach < -HALF + 1.2) and np.all(hi_reach > HALF - 1.2)


def test_costs_are_consistent_after_rewiring(tree):
    assert tree.rewires > 0  # rewiring happened, so propagation was exercised
    assert tree.cost[0] == 0.0
    edge = tree.edge_lengths()
    np.testing.assert_allclose(tree.cost[1:], tree.cost[tree.parent[1:]] + edge[1:], rtol=0, atol=1e-9)
    for i in range(0, tree.num_nodes, 37):  # cost is also the path length to the root
        path = tree.nodes[tree.path_to_root(i)]
        assert abs(np.linalg.norm(np.diff(path, axis=0), axis=1).sum() - tree.cost[i]) < 1e-9
    straight = np.linalg.norm(tree.nodes[:, :2] - tree.nodes[0, :2], axis=1)
    assert np.all(tree.cost >= straight - 1e-9)
    assert np.median(tree.cost[1:] / straight[1:]) < 1.3  # RRT* paths are near-straight in an open room


def test_every_edge_is_collision_free_exact_and_dense(tree, world):
    obstacles = band_xy(world, PARAMS)
    assert min_edge_clearance_2d(tree, obstacles).min() >= PARAMS.rho - 1e-9
    # dense 3D check against every point (floor and ceiling included), 1 cm along each edge
    from scipy.spatial import cKDTree

    kd = cKDTree(world)
    child = np.arange(1, tree.num_nodes)
    a, b = tree.nodes[child], tree.nodes[tree.parent[child]]
    t = np.linspace(0.0, 1.0, 101)
    pts = (a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]).reshape(-1, 3)
    d, _ = kd.query(pts)
    assert d.min() >= PARAMS.rho - 1e-9


def test_no_node_within_rho_and_object_exclusion(tree, world):
    from scipy.spatial import cKDTree

    d, _ = cKDTree(band_xy(world, PARAMS)).query(tree.nodes[:, :2])
    assert d.min() >= PARAMS.rho
    d_obj = np.linalg.norm(tree.nodes[:, :2] - CENTROID[:2], axis=1)
    assert d_obj.min() >= PARAMS.object_exclusion


def test_root_lies_in_goal_region_clear_and_facing_open_space(tree, world):
    from scipy.spatial import cKDTree

    root = tree.nodes[0]
    assert abs(np.linalg.norm(root[:2] - CENTROID[:2]) - PARAMS.goal_radius) < 1e-9
    assert root[2] == CENTROID[2] and tree.goal_radius == PARAMS.goal_radius
    d, _ = cKDTree(band_xy(world, PARAMS)).query(root[:2])
    assert d >= max(PARAMS.goal_clearance, PARAMS.rho)


def test_root_faces_away_from_a_nearby_wall():
    # object 1.3 m from the west wall: the west half of the r1 circle is outside or blocked
    obj = (-HALF + 1.3, 0.0, 0.3)
    pts = room_points(boxes=(obj,))
    centroid = np.array([obj[0], obj[1], ALT])
    tree = RRTStar(dataclasses.replace(PARAMS, iterations=50)).build(pts, LO, HI, centroid, np.random.default_rng(1))
    assert tree.nodes[0, 0] > centroid[0] + 1.0  # on the open (east) side


def test_points_outside_the_altitude_band_do_not_block(world):
    # a table top 0.7 m below the flight plane, across the whole room: outside the +-0.5 m band
    g = np.arange(-HALF + 0.5, HALF - 0.5, 0.1)
    table = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    pts = np.concatenate([world, np.column_stack([table, np.full(len(table), ALT + 0.7)])])
    tree = RRTStar(dataclasses.replace(PARAMS, iterations=300)).build(pts, LO, HI, CENTROID, np.random.default_rng(0))
    assert tree.num_nodes > 100


# --- determinism --------------------------------------------------------------------------------
def test_same_seed_same_tree_different_seed_different_tree(world, tree):
    again = RRTStar(PARAMS).build(world, LO, HI, CENTROID, np.random.default_rng(0))
    assert np.array_equal(again.nodes, tree.nodes) and np.array_equal(again.parent, tree.parent)
    assert np.array_equal(again.cost, tree.cost)
    other = RRTStar(PARAMS).build(world, LO, HI, CENTROID, np.random.default_rng(1))
    assert other.num_nodes != tree.num_nodes or not np.array_equal(other.nodes, tree.nodes)


def test_tree_save_load_roundtrip(tree, tmp_path):
    tree.save(tmp_path / "tree.npz")
    back = Tree.load(tmp_path / "tree.npz")
    assert np.array_equal(back.nodes, tree.nodes) and np.array_equal(back.parent, tree.parent)
    assert np.array_equal(back.cost, tree.cost) and back.goal_radius == tree.goal_radius


# --- clear errors -------------------------------------------------------------------------------
def test_enclosed_centroid_raises_clear_error(world):
    rng = np.random.default_rng(0)
    r = rng.uniform(0.6, 3.0, 6000)
    a = rng.uniform(0, 2 * np.pi, 6000)
    clutter = np.column_stack([CENTROID[0] + r * np.cos(a), CENTROID[1] + r * np.sin(a), np.full(6000, ALT)])
    pts = np.concatenate([world, clutter])
    with pytest.raises(PlanningError, match=r"goal_radius.*r1|r1.*goal_radius") as exc:
        RRTStar(PARAMS).build(pts, LO, HI, CENTROID, np.random.default_rng(0))
    assert isinstance(exc.value, SingerError) and "enclosed" in str(exc.value)


def test_bounds_without_free_space_raise_clear_error():
    g = np.arange(-2.0, 2.0 + 1e-9, 0.3)
    fill = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    pts = np.column_stack([fill, np.full(len(fill), ALT)])
    with pytest.raises(PlanningError, match="no free space"):
        RRTStar(PARAMS).build(pts, [-2, -2, -3], [2, 2, 0], np.array([0.0, 0.0, ALT]), np.random.default_rng(0))


@pytest.mark.parametrize(
    "points, lo, centroid, match",
    [
        (np.zeros((5, 2)), LO, CENTROID, r"\[M, 3\]"),
        (None, LO, np.array([0.0, 0.0, 1.0]), "outside the scene bounds"),
        (None, np.array([HALF, -HALF, -HEIGHT]), CENTROID, "empty in x/y"),
    ],
)
def test_bad_inputs_raise_clear_errors(world, points, lo, centroid, match):
    with pytest.raises(PlanningError, match=match):
        RRTStar(PARAMS).build(world if points is None else points, lo, HI, centroid, np.random.default_rng(0))


def test_low_object_is_approached_at_the_minimum_flight_altitude(world):
    """A chair seat at 0.5 m: the tree is planned at planner.altitude[0] so the floor does not block."""
    low = np.array([CENTROID[0], CENTROID[1], -0.5])
    params = dataclasses.replace(PARAMS, iterations=200, altitude=[1.0, 2.0])
    tree = RRTStar(params).build(world, LO, HI, low, np.random.default_rng(0))
    assert np.all(tree.nodes[:, 2] == -1.0)
    np.testing.assert_allclose(tree.centroid, low)
    with pytest.raises(ConfigError, match="planner.altitude"):
        dataclasses.replace(PARAMS, altitude=[2.0, 1.0])


def test_object_on_the_floor_below_the_navigable_bounds_gets_a_tree(world):
    """A ball 0.15 m up, under bounds that keep the drone 0.4 m off the floor: planned at planner.altitude[0]."""
    ball = np.array([CENTROID[0], CENTROID[1], -0.15])
    tree = RRTStar(dataclasses.replace(PARAMS, iterations=200)).build(world, LO, HI - [0, 0, 0.4], ball,
                                                                       np.random.default_rng(0))
    assert tree.num_nodes > 10 and np.all(tree.nodes[:, 2] == -1.0)
