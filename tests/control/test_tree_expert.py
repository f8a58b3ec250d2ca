"""Tree expert: node choice, flying home along the tree from any node, DAgger labels that match the rollouts'."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

from singer_core.control import ExpertMap, MPCExpert, MPCParams, TreeExpert, TreeExpertParams, track
from singer_core.dynamics import DroneParams, hover_state
from singer_core.errors import ConfigError
from singer_core.planning import RRTStar, RRTStarParams, TrajectoryParams, Tree, shape_trajectory
from singer_core.planning.branches import resample_by_arc_length
from singer_core.render.camera import CameraParams
from singer_core.sim import SimParams, Simulator
from tests.configs import load_group as load
from tests.sim.test_simulator import wall_scene

CONF = Path(__file__).resolve().parents[2] / "conf"
CENTROID = np.array([1.0, 0.0, -1.5])  # an object 2 m in front of the wall at x = 3




@pytest.fixture(scope="module")
def drone() -> DroneParams:
    return load(DroneParams, CONF / "drone" / "default.yaml")


@pytest.fixture(scope="module")
def expert(drone) -> TreeExpert:
    mpc = MPCExpert(dataclasses.replace(load(MPCParams, CONF / "expert" / "mpc.yaml"), codegen=False), drone)
    return TreeExpert(load(TreeExpertParams, CONF / "expert" / "tree_expert.yaml"), mpc,
                      load(TrajectoryParams, CONF / "trajectory" / "default.yaml"))


@pytest.fixture(scope="module")
def scene():
    return wall_scene()


@pytest.fixture(scope="module")
def emap(scene) -> ExpertMap:
    planner = dataclasses.replace(load(RRTStarParams, CONF / "planner" / "rrt_star.yaml"), iterations=500)
    solid = scene.opaque_points(0.3)
    tree = RRTStar(planner).build(solid, scene.bounds_min, scene.bounds_max, CENTROID, np.random.default_rng(0))
    return ExpertMap.build(tree, solid)


def chain(points: np.ndarray, centroid: np.ndarray) -> Tree:
    """A tree that is one branch: node 0 (the root) is points[-1], each node's parent the next point."""
    nodes = np.asarray(points[::-1], np.float64)
    parent = np.arange(-1, len(nodes) - 1)
    cost = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(nodes, axis=0), axis=1))]
    return Tree(nodes, parent, cost, np.asarray(centroid, np.float64), 1.75)


def test_yaml_loads_and_bad_values_name_the_key():
    p = load(TreeExpertParams, CONF / "expert" / "tree_expert.yaml")
    assert isinstance(p, TreeExpertParams) and p.candidates >= 1
    with pytest.raises(ConfigError, match="tree_expert.candidates"):
        dataclasses.replace(p, candidates=0)
    with pytest.raises(ConfigError, match="tree_expert.replan_error"):
        dataclasses.replace(p, replan_error=0.0)


def test_node_choice_joins_the_nearest_reachable_edge_and_never_goes_back(expert):
    # two branches to the root at (0, 0): A = 2 (2, 1) -> 1 (1, 1) -> root, B = 4 (2.5, -1.3) -> 3 (1, -1.3) -> root,
    # and a wall along y = 0.3 for x in [1.5, 3] between the drone at (2.5, 0) and branch A
    wx, wz = np.meshgrid(np.arange(1.5, 3.01, 0.05), -np.arange(31) * 0.1)
    wall = np.stack([wx.ravel(), np.full(wx.size, 0.3), wz.ravel()], axis=1)
    nodes = np.array([[0.0, 0.0, -1.5], [1.0, 1.0, -1.5], [2.0, 1.0, -1.5], [1.0, -1.3, -1.5], [2.5, -1.3, -1.5]])
    parent = np.array([-1, 0, 1, 0, 3])
    cost = np.r_[0.0, np.sqrt(2), np.sqrt(2) + 1, np.hypot(1, 1.3), np.hypot(1, 1.3) + 1.5]
    tree = Tree(nodes, parent, cost, np.array([-1.75, 0.0, -1.5]), 1.75)
    emap, free = ExpertMap.build(tree, wall), ExpertMap.build(tree, wall + [0.0, 20.0, 0.0])  # wall out of the way
    starts = np.array([
        [1.9, 0.9, -1.5],   # alongside edge 2 -> 1, past node 2: heads for node 1, not back to node 2
        [2.6, 0.95, -1.5],  # before node 2 on its edge: heads for node 2
        [2.5, 0.0, -1.5],   # edge 2 -> 1 is nearest (1 m) but behind the wall; edge 4 -> 3 (1.3 m) is reachable
    ])
    assert expert.choose_nodes(emap, starts).tolist() == [1, 2, 4]
    assert expert.choose_nodes(free, starts).tolist() == [1, 2, 2]
    # 0.05 m from the wall nothing is reachable: the nearest edge anyway (the MPC gets the drone clear first)
    assert expert.choose_nodes(emap, np.array([[2.5, 0.25, -1.5]])).tolist() == [2]


def fly_home(expert: TreeExpert, emap: ExpertMap, sim: Simulator, x0: np.ndarray, theta: np.ndarray, seconds: float):
    state, simstate = expert.initialize_state(), sim.reset(x0[None], theta[None])
    xs = [simstate.x[0].copy()]
    for _ in range(int(seconds / sim.drone.dt)):
        state, u, _ = expert.step(emap, state, simstate.x[0], theta)
        simstate, _ = sim.step(simstate, u[None])
        xs.append(simstate.x[0].copy())
    return state, simstate, np.array(xs)


def test_expert_flies_home_from_tree_nodes_without_collision(expert, emap, scene, drone):
    """From the farthest leaves (hovering, any heading) and with a randomised airframe, the expert
    ends at rest at the root: the tree's goal point next to the object."""
    sim = Simulator(scene, drone, CameraParams(8, 8, 90.0, 0.05, 50.0), SimParams(0.3, 2.0, 1.0))
    tree = emap.tree
    root = tree.nodes[0]
    far = np.argsort(-tree.cost)[:3]
    for j, (i, scale) in enumerate(zip(far, ([0.75, 1.25], [1.25, 0.8], [1.0, 1.0]))):
        x0 = hover_state(tree.nodes[i] + [0.1, -0.1, 0.05], yaw=2.0 * j)
        theta = drone.theta * np.array(scale)
        state, simstate, xs = fly_home(expert, emap, sim, x0, theta, tree.cost[i] / 1.0 + 6.0)
        assert not simstate.collided[0] and not simstate.out_of_bounds[0]
        assert np.linalg.norm(xs[-1, :3] - root) < 0.15 and np.linalg.norm(xs[-1, 3:6]) < 0.1
        assert np.linalg.norm(xs[-1, :3] - CENTROID) < 2.0  # inside the evaluation's goal region
        assert state.plans >= 2 and state.mpc.failures == 0


def test_relabelling_states_on_a_branch_gives_the_rollouts_actions(expert, drone):
    """States the MPC visited tracking a shaped branch get, from a tree made of that branch (nodes ~0.8 m
    apart, as RRT* steps), the command it applied there: the label is the same expert, re-planned from the
    state."""
    corners = np.array([[-3.0, -2.0, -1.5], [-1.5, -1.5, -1.5], [0.0, -0.5, -1.5], [1.0, 0.5, -1.5], [1.2, 2.0, -1.5]])
    path = resample_by_arc_length(corners, 9)
    centroid = np.array([2.5, 3.0, -1.2])
    traj = shape_trajectory(path, centroid, expert.trajectory, drone)
    theta = drone.theta * np.array([1.2, 0.9])
    flown = track(expert.mpc, drone, traj, traj.x_ref[0], theta)
    emap = ExpertMap.build(chain(path, centroid), np.array([[50.0, 50.0, 50.0]]))
    k = np.arange(10, len(flown.u) - 10, 5)
    out = expert.relabel(emap, flown.x[k], theta)
    assert out.success.all() and not out.fallbacks.any()
    assert np.all(np.diff(out.nodes) <= 0)  # it follows the branch: heads for nodes ever closer to the root
    err = np.abs(out.actions - flown.u[k])
    assert np.median(err[:, 0]) < 0.005 and err[:, 0].max() < 0.03  # normalised thrust
    assert np.median(err[:, 1:]) < 0.05 and err[:, 1:].max() < 0.35  # body rates, rad/s (where the path turns)
    # Labels depend on the state alone: the same states in another order and one by one get the same labels.
    rev = expert.relabel(emap, flown.x[k][::-1], theta)
    np.testing.assert_array_equal(rev.actions[::-1], out.actions)
    np.testing.assert_array_equal(expert.relabel(emap, flown.x[k[3]], theta).actions[0], out.actions[3])


def test_relabelling_at_the_goal_holds_and_a_drone_flying_past_is_told_to_brake(expert, drone):
    path = np.array([[-3.0, 0.0, -1.5], [0.0, 0.0, -1.5]])
    emap = ExpertMap.build(chain(path, np.array([1.75, 0.0, -1.5])), np.array([[50.0, 50.0, 50.0]]))
    at_goal = hover_state(np.array([0.0, 0.0, -1.5]), 0.0)  # at the root, facing the object
    past = at_goal.copy()
    past[:3], past[3:6] = [0.5, 0.0, -1.5], [1.5, 0.0, 0.0]  # overshooting towards the object at 1.5 m/s
    out = expert.relabel(emap, np.stack([at_goal, past]), drone.theta)
    np.testing.assert_allclose(out.actions[0], [drone.hover_thrust, 0.0, 0.0, 0.0], atol=1e-3)
    # braking along +x means pitching up: a positive pitch rate (body y, FRD) on a drone level at the start
    assert out.actions[1, 2] > 0.5


def test_a_fast_drone_beside_a_branch_joins_it_from_its_lead_point(expert, drone):
    """Flying at 1.4 m/s across a branch 0.3 m away: joined straight, the reference would have to start from
    rest (the branch lies behind the direction of flight); through the lead point it keeps most of the speed,
    and the label brakes less violently."""
    path = np.stack([np.zeros(8), np.arange(8) * 0.75, np.full(8, -1.5)], axis=1)
    emap = ExpertMap.build(chain(path, np.array([0.0, 7.0, -1.5])), np.array([[50.0, 50.0, 50.0]]))
    x = hover_state(np.array([0.3, 1.0, -1.5]), float(np.arctan2(6.0, -0.3)))  # facing the object
    x[3] = 1.4
    direct = TreeExpert(dataclasses.replace(expert.params, lead_speed_ratio=0.0), expert.mpc, expert.trajectory)
    led_ref, led_fell = expert.reference(emap, x)
    flat_ref, _ = direct.reference(emap, x)
    assert not led_fell and np.linalg.norm(led_ref.velocity[0]) > 0.5 * 1.4 > np.linalg.norm(flat_ref.velocity[0])
    led_u, flat_u = expert.relabel(emap, x[None], drone.theta).actions[0], direct.relabel(emap, x[None], drone.theta).actions[0]
    assert led_u[0] > flat_u[0] and np.abs(led_u[1:3]).max() < np.abs(flat_u[1:3]).max()


def strayed_states(emap: ExpertMap, n: int, seed: int = 0) -> np.ndarray:
    """[n, 10] states as a policy visits them: near tree nodes, off by up to 0.4 m, moving up to 1 m/s each way,
    tilted and turned; one hovering at the root (the hold) and one flying past it."""
    rng = np.random.default_rng(seed)
    tree = emap.tree
    at = rng.choice(np.arange(1, tree.num_nodes), n - 2, replace=False)
    x = np.stack([hover_state(tree.nodes[i] + rng.uniform(-0.4, 0.4, 3), rng.uniform(-np.pi, np.pi)) for i in at])
    x[:, 3:6] = rng.uniform(-1.0, 1.0, (len(x), 3))
    tilt = rng.normal(0.0, 0.05, (len(x), 3))
    x[:, 6:9] += tilt
    x[:, 6:10] /= np.linalg.norm(x[:, 6:10], axis=1, keepdims=True)
    root = hover_state(tree.nodes[tree.root], 0.0)
    past = root.copy()
    past[3:6] = [1.2, 0.0, 0.0]
    return np.vstack([x, root, past])


def test_fast_relabel_is_the_pre_speed_up_path_bit_for_bit(expert, emap, drone):
    """The relabel speed-up (DM-native SQP, the speed profile's fast loop) changes no label: the same nodes,
    successes, fallbacks and commands to the bit as the pre-speed-up code (benchmarks/bench_relabel.py keeps it
    verbatim), on states a policy strays to."""
    from benchmarks.bench_relabel import legacy_path

    x = strayed_states(emap, 24)
    theta = drone.theta * np.random.default_rng(1).uniform(0.8, 1.2, (len(x), 2))
    fast = expert.relabel(emap, x, theta)
    with legacy_path():
        old = expert.relabel(emap, x, theta)
    assert fast.success.all()
    for name in ("actions", "nodes", "success", "fallbacks"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(old, name), err_msg=name)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc for code generation")
def test_relabel_with_compiled_qp_data_is_bit_identical(expert, emap, drone, tmp_path):
    """expert.codegen (on by default) relabels with the MPC's QP data compiled: the labels are the virtual machine's exactly
    (a 0.5 s horizon keeps the compile short)."""
    short = dataclasses.replace(expert.mpc.params, horizon_s=0.5, cache_dir=str(tmp_path))
    vm, cg = (TreeExpert(expert.params, MPCExpert(dataclasses.replace(short, codegen=c), drone), expert.trajectory)
              for c in (False, True))
    x = strayed_states(emap, 16, seed=2)
    a, b = vm.relabel(emap, x, drone.theta), cg.relabel(emap, x, drone.theta)
    for name in ("actions", "nodes", "success", "fallbacks"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
