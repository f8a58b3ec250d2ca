"""Trajectory shaping: flatness references agree with the dynamics, bounds hold, yaw ends on the object."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from singer_core.dynamics.quadrotor import DroneParams, rk4_step
from singer_core.errors import ConfigError
from singer_core.planning.trajectory import Trajectory, TrajectoryError, TrajectoryParams, shape_trajectory
from tests.configs import load_group as load

CONF = Path(__file__).resolve().parents[2] / "conf"
# a curved 2-D branch at constant altitude, flown leaf -> goal, and the object next to the goal
PATH = np.array([[0.0, 0.0, -1.5], [2.0, 0.5, -1.5], [3.0, 2.0, -1.5], [2.5, 4.0, -1.5], [4.0, 5.0, -1.5]])
CENTROID = np.array([5.0, 5.5, -0.8])




@pytest.fixture(scope="module")
def drone() -> DroneParams:
    return load(DroneParams, CONF / "drone" / "default.yaml")


@pytest.fixture(scope="module")
def params() -> TrajectoryParams:
    return load(TrajectoryParams, CONF / "trajectory" / "default.yaml")


@pytest.fixture(scope="module")
def traj(params: TrajectoryParams, drone: DroneParams) -> Trajectory:
    return shape_trajectory(PATH, CENTROID, params, drone)


def wrap(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def test_yaml_loads_into_params(params: TrajectoryParams) -> None:
    assert isinstance(params, TrajectoryParams)
    assert params.v_max > 0 and params.a_max > 0


@pytest.mark.parametrize(
    ("change", "key"),
    [({"v_max": -1.0}, "trajectory.v_max"), ({"a_max": float("nan")}, "trajectory.a_max"),
     ({"yaw_blend_start": 0.8, "yaw_blend_end": 0.2}, "trajectory.yaw_blend_start"),
     ({"rate_margin": 1.5}, "trajectory.rate_margin")],
)  # fmt: skip
def test_params_validation_names_the_key(params: TrajectoryParams, change: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=key):
        dataclasses.replace(params, **change)


def test_samples_at_control_rate_rest_to_rest(traj: Trajectory, drone: DroneParams) -> None:
    assert np.allclose(np.diff(traj.t), drone.dt)
    assert traj.x_ref.shape == (len(traj.t), 10) and traj.u_ref.shape == (len(traj.t), 4)
    assert np.allclose(traj.position[0], PATH[0], atol=1e-9) and np.allclose(traj.position[-1], PATH[-1], atol=1e-9)
    assert np.linalg.norm(traj.velocity[0]) < 1e-6 and np.linalg.norm(traj.velocity[-1]) < 1e-9
    assert np.allclose(traj.u_ref[-1], [drone.hover_thrust, 0, 0, 0], atol=1e-9)  # hovering at the goal
    assert np.allclose(traj.position[:, 2], -1.5, atol=1e-9)  # constant altitude is kept
    assert np.all(np.diff(traj.arc_length) >= -1e-12)  # never flies backwards


def test_spline_passes_through_waypoints(traj: Trajectory, params: TrajectoryParams, drone: DroneParams) -> None:
    gaps = np.min(np.linalg.norm(traj.position[None] - PATH[:, None], axis=2), axis=1)
    assert np.all(gaps <= 0.5 * params.v_max * drone.dt + 1e-9)  # within half a sample spacing


def test_bounds_hold(traj: Trajectory, params: TrajectoryParams, drone: DroneParams) -> None:
    assert np.linalg.norm(traj.velocity, axis=1).max() <= params.v_max * 1.001
    assert np.linalg.norm(traj.acceleration, axis=1).max() <= params.a_max * 1.01
    assert np.all(np.abs(traj.body_rates) <= params.rate_margin * np.asarray(drone.omega_max) + 1e-9)
    thrust = traj.u_ref[:, 0]
    assert thrust.min() >= drone.thrust_min and thrust.max() <= drone.thrust_max


def test_flatness_references_reproduce_the_spline(traj: Trajectory, drone: DroneParams) -> None:
    x, u = traj.x_ref, traj.u_ref
    pred = rk4_step(x[:-1], u[:-1], drone.theta, drone.dt, drone.substeps, drone.gravity)
    err = np.abs(pred - x[1:])
    assert err[:, 0:3].max() < 1e-4  # m per step
    assert err[:, 3:6].max() < 2e-3  # m/s per step
    assert err[:, 6:10].max() < 1e-9  # the body rates are the exact zero-order-hold rotation
    # open loop over the whole flight: integrating u_ref stays on the spline
    state = x[:1]
    drift = []
    for k in range(len(u) - 1):
        state = rk4_step(state, u[k : k + 1], drone.theta, drone.dt, drone.substeps, drone.gravity)
        drift.append(np.linalg.norm(state[0, :3] - x[k + 1, :3]))
    assert max(drift) < 0.01


def test_attitude_matches_thrust_direction(traj: Trajectory, drone: DroneParams) -> None:
    from singer_core.geometry import quat_rotate

    z_b = quat_rotate(traj.quat, np.array([0.0, 0.0, 1.0]))
    t = np.array([0.0, 0.0, drone.gravity]) - traj.acceleration
    assert np.allclose(z_b, t / np.linalg.norm(t, axis=1, keepdims=True), atol=1e-9)
    assert np.allclose(np.linalg.norm(traj.quat, axis=1), 1.0)
    assert np.all(np.sum(traj.quat[1:] * traj.quat[:-1], axis=1) > 0)  # sign-continuous


def test_default_yaw_looks_at_the_centroid_all_along(traj: Trajectory, params: TrajectoryParams) -> None:
    """The shipped default (blend 0..0): every frame of the expert's flight shows the object, as the policy needs."""
    assert params.yaw_blend_start == params.yaw_blend_end == 0.0
    to_obj = CENTROID[None, :2] - traj.position[:, :2]
    assert np.abs(wrap(traj.yaw - np.arctan2(to_obj[:, 1], to_obj[:, 0]))).max() < 1e-6
    assert np.abs(np.diff(traj.yaw)).max() < 0.1


def test_yaw_starts_along_path_and_ends_on_centroid(params: TrajectoryParams, drone: DroneParams) -> None:
    traj = shape_trajectory(PATH, CENTROID, dataclasses.replace(params, yaw_blend_start=0.2, yaw_blend_end=0.7), drone)
    heading = np.arctan2(*(traj.position[3] - traj.position[0])[[1, 0]])
    assert abs(wrap(traj.yaw[0] - heading)) < 0.05
    to_obj = CENTROID[:2] - traj.position[-1, :2]
    assert abs(wrap(traj.yaw[-1] - np.arctan2(to_obj[1], to_obj[0]))) < 1e-6
    assert np.abs(np.diff(traj.yaw)).max() < 0.1  # continuous (unwrapped), no flips


def test_object_behind_start_turns_smoothly(params: TrajectoryParams, drone: DroneParams) -> None:
    line = np.array([[0.0, 0.0, -1.0], [4.0, 0.0, -1.0]])
    params = dataclasses.replace(params, yaw_blend_start=0.2, yaw_blend_end=0.7)
    tr = shape_trajectory(line, np.array([2.0, -0.5, -1.0]), params, drone)  # passed on the way: ends behind
    to_obj = np.array([2.0, -0.5]) - tr.position[-1, :2]
    assert abs(wrap(tr.yaw[-1] - np.arctan2(to_obj[1], to_obj[0]))) < 1e-6
    assert abs(wrap(tr.yaw[0])) < 1e-6  # started along the line
    assert np.abs(np.diff(tr.yaw)).max() < 0.15
    assert np.all(np.abs(tr.body_rates) <= params.rate_margin * np.asarray(drone.omega_max) + 1e-9)


def test_long_straight_line_cruises_at_v_max(params: TrajectoryParams, drone: DroneParams) -> None:
    line = np.array([[0.0, 0.0, -1.0], [12.0, 0.0, -1.0]])
    tr = shape_trajectory(line, np.array([13.0, 1.0, -1.0]), params, drone)
    speed = np.linalg.norm(tr.velocity, axis=1)
    assert 0.97 * params.v_max <= speed.max() <= 1.001 * params.v_max
    assert np.allclose(tr.position[:, 1:], [0.0, -1.0], atol=1e-9)


def test_sharp_corner_slows_down_within_bounds(params: TrajectoryParams, drone: DroneParams) -> None:
    corner = np.array([[0.0, 0.0, -1.0], [3.0, 0.0, -1.0], [3.0, 0.3, -1.0], [3.0, 3.0, -1.0]])
    tr = shape_trajectory(corner, np.array([4.0, 4.0, -1.0]), params, drone)
    assert np.linalg.norm(tr.acceleration, axis=1).max() <= params.a_max * 1.01
    assert np.all(np.abs(tr.body_rates) <= params.rate_margin * np.asarray(drone.omega_max) + 1e-9)


def test_inputs_scale_with_theta_and_window_pads(traj: Trajectory, drone: DroneParams) -> None:
    theta = np.array([1.3 * drone.mass, 0.8 * drone.k_th])
    u = traj.inputs(theta)
    assert np.allclose(u[:, 0], traj.u_ref[:, 0] * (1.3 / 0.8)) and np.allclose(u[:, 1:], traj.body_rates)
    x_ref, u_ref = traj.window(len(traj.t) - 3, 10, theta)
    assert x_ref.shape == (11, 10) and u_ref.shape == (10, 4)
    assert np.allclose(x_ref[2:], traj.x_ref[-1]) and np.allclose(u_ref[2:], u[-1])


def test_duplicate_waypoints_are_merged(params: TrajectoryParams, drone: DroneParams) -> None:
    doubled = np.repeat(PATH, 2, axis=0)
    tr = shape_trajectory(doubled, CENTROID, params, drone)
    assert np.allclose(tr.position[-1], PATH[-1])


@pytest.mark.parametrize(
    "path",
    [np.zeros((1, 3)), np.zeros((4, 2)), np.array([[0.0, 0.0, -1.0], [np.nan, 1.0, -1.0]]), np.zeros((3, 3))],
)
def test_bad_paths_raise(path: np.ndarray, params: TrajectoryParams, drone: DroneParams) -> None:
    with pytest.raises(TrajectoryError, match="trajectory"):
        shape_trajectory(path, CENTROID, params, drone)


def test_bad_centroid_raises(params: TrajectoryParams, drone: DroneParams) -> None:
    with pytest.raises(TrajectoryError, match="centroid"):
        shape_trajectory(PATH, np.array([1.0, 2.0]), params, drone)


@pytest.mark.parametrize(("v0", "slowest"), [([1.0, 0.25, 0.0], 0.95), ([1.5, 0.0, 0.0], 0.95), ([0.6, 1.0, 0.1], 0.8)])
def test_moving_start_leaves_at_the_drones_velocity(traj: Trajectory, params: TrajectoryParams, drone: DroneParams,
                                                    v0: list[float], slowest: float) -> None:
    """Re-planned from a moving drone, the reference starts where it is, along its velocity, at its speed (a
    few % off from the smoothing and the dilation; slower where leaving along v0 means turning harder than
    a_max allows at that speed: the third start is 45 degrees off the first chord), stays within the bounds
    and still ends at rest at the goal."""
    tr = shape_trajectory(PATH, CENTROID, params, drone, v0=np.array(v0))
    np.testing.assert_allclose(tr.position[0], PATH[0], atol=1e-9)
    speed, v0_norm = np.linalg.norm(tr.velocity[0]), np.linalg.norm(v0)
    assert tr.velocity[0] @ np.array(v0) / (speed * v0_norm) > 0.999
    assert slowest * v0_norm <= speed <= 1.05 * v0_norm
    assert np.linalg.norm(tr.velocity[-1]) < 1e-9 and np.allclose(tr.position[-1], PATH[-1], atol=1e-9)
    assert np.linalg.norm(tr.velocity, axis=1).max() <= params.v_max * 1.001
    assert np.all(np.abs(tr.body_rates) <= params.rate_margin * np.asarray(drone.omega_max) + 1e-9)
    assert tr.duration < traj.duration  # no standing start to accelerate from
    pred = rk4_step(tr.x_ref[:-1], tr.u_ref[:-1], drone.theta, drone.dt, drone.substeps, drone.gravity)
    assert np.abs(pred - tr.x_ref[1:])[:, 0:3].max() < 1e-4  # still dynamically consistent


def test_start_at_rest_or_moving_away_is_the_rest_to_rest_branch(traj: Trajectory, params: TrajectoryParams,
                                                                  drone: DroneParams) -> None:
    for v0 in (None, np.zeros(3), np.array([-1.0, -0.2, 0.0])):  # away from the first chord: brake first (MPC)
        tr = shape_trajectory(PATH, CENTROID, params, drone, v0=v0)
        for f in ("t", "position", "velocity", "quat", "body_rates", "collective_acc"):
            np.testing.assert_array_equal(getattr(tr, f), getattr(traj, f))
    with pytest.raises(TrajectoryError, match="v0"):
        shape_trajectory(PATH, CENTROID, params, drone, v0=np.array([1.0, np.nan, 0.0]))


def test_hold_trajectory_hovers_looking_at_the_object(drone: DroneParams) -> None:
    from singer_core.planning.trajectory import hold_trajectory

    tr = hold_trajectory(np.array([1.0, 2.0, -1.5]), CENTROID, drone, 2.0)
    assert len(tr.t) == 41 and np.allclose(tr.u_ref, [drone.hover_thrust, 0, 0, 0])
    assert abs(wrap(tr.yaw[0] - np.arctan2(CENTROID[1] - 2.0, CENTROID[0] - 1.0))) < 1e-9
    pred = rk4_step(tr.x_ref[:-1], tr.u_ref[:-1], drone.theta, drone.dt, drone.substeps, drone.gravity)
    np.testing.assert_allclose(pred, tr.x_ref[1:], atol=1e-9)


def test_a_gentler_final_stop_brakes_over_a_longer_approach(traj: Trajectory, params: TrajectoryParams,
                                                            drone: DroneParams) -> None:
    line = np.array([[0.0, 0.0, -1.0], [10.0, 0.0, -1.0]])
    sharp = shape_trajectory(line, np.array([11.75, 0.0, -1.0]), params, drone)
    soft = shape_trajectory(line, np.array([11.75, 0.0, -1.0]), dataclasses.replace(params, a_stop=0.5), drone)
    for tr in (sharp, soft):
        assert np.linalg.norm(tr.velocity[-1]) < 1e-9 and np.allclose(tr.position[-1], line[-1])
        assert np.linalg.norm(tr.acceleration, axis=1).max() <= params.a_max * 1.01
    remaining = 10.0 - soft.arc_length
    speed = np.linalg.norm(soft.velocity, axis=1)
    assert np.all(speed <= np.sqrt(2 * 0.5 * remaining) + 0.1)  # the stopping envelope (plus the time smoothing)
    # braking from cruise starts ~2.3 m before the goal instead of ~0.8 m
    brake_sharp = 10.0 - sharp.arc_length[np.flatnonzero(np.linalg.norm(sharp.velocity, axis=1) >= 1.4)[-1]]
    brake_soft = 10.0 - soft.arc_length[np.flatnonzero(speed >= 1.4)[-1]]
    assert brake_sharp < 1.2 and brake_soft > 1.8
    assert shape_trajectory(PATH, CENTROID, dataclasses.replace(params, a_stop=0.0), drone).duration == traj.duration
    with pytest.raises(ConfigError, match="trajectory.a_stop"):
        dataclasses.replace(params, a_stop=5.0)


def test_speed_profile_is_the_plain_loop_bit_for_bit(params: TrajectoryParams, drone: DroneParams) -> None:
    """The speed profile's fast loop (Python floats, skipping where the speed cannot rise) returns the pre-speed-up
    loop's profile exactly: on real paths' curvature (from rest and moving) and on rough random curvature."""
    from benchmarks.bench_relabel import legacy_speed_profile
    from singer_core.planning import trajectory as tr

    cases = []
    for path, v0 in ((PATH, 0.0), (PATH, 1.2), (PATH[[0, 1, 2]] + [0.3, 0.0, 0.0], 2.5)):
        arc = tr._ArcSpline(path, params.arc_step)
        s = np.linspace(0.0, arc.length, int(np.ceil(arc.length / params.arc_step)) + 1)
        cases.append((np.linalg.norm(arc.eval(s)[2], axis=1), arc.length / (len(s) - 1), params.v_max, params.a_max, v0))
    rng = np.random.default_rng(0)
    for n in (2, 3, 50, 700):
        cases.append((np.abs(rng.normal(0.0, 2.0, n)), 0.01, rng.uniform(0.5, 3.0), rng.uniform(0.5, 3.0), rng.uniform(0, 3)))
    for kappa, ds, v_max, a_max, v0 in cases:
        np.testing.assert_array_equal(tr._speed_profile(kappa, ds, v_max, a_max, v0),
                                      legacy_speed_profile(kappa, ds, v_max, a_max, v0))
