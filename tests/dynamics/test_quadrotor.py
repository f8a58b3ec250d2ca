"""Quadrotor model: NumPy/CasADi agreement, physical invariants, parameter validation, YAML loading."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from singer_core.dynamics import (
    INPUT_DIM,
    STATE_DIM,
    THETA_DIM,
    DroneParams,
    DynamicsError,
    casadi_step_function,
    clip_input,
    hover_input,
    hover_state,
    rk4_step,
    step,
    xdot_casadi,
    xdot_np,
)
from singer_core.errors import ConfigError
from singer_core.geometry import quat_from_axis_angle, quat_to_rotmat, yaw_of
from tests.configs import load_group


@pytest.fixture(scope="module")
def params() -> DroneParams:
    return load_group(DroneParams, "drone/default")


def random_batch(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random states (unit quaternions), inputs within and beyond bounds, and perturbed theta."""
    x = rng.normal(size=(n, STATE_DIM))
    x[:, 6:] /= np.linalg.norm(x[:, 6:], axis=1, keepdims=True)
    u = np.concatenate([rng.uniform(0, 1, (n, 1)), rng.uniform(-5, 5, (n, 3))], axis=1)
    theta = np.stack([rng.uniform(0.8, 1.5, n), rng.uniform(20, 35, n)], axis=1)
    return x, u, theta


# --- the YAML and the parameters ------------------------------------------------------------------


def test_yaml_loads_into_params(params: DroneParams) -> None:
    assert isinstance(params, DroneParams)
    assert params.mass == pytest.approx(1.144)
    assert params.hover_thrust == pytest.approx(0.41, abs=1e-4)
    assert params.dt == pytest.approx(0.05)
    assert params.substeps == 5
    np.testing.assert_array_equal(params.u_min, [0.0, -5.0, -5.0, -5.0])
    np.testing.assert_array_equal(params.u_max, [1.0, 5.0, 5.0, 5.0])
    np.testing.assert_array_equal(params.theta, [params.mass, params.k_th])


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("mass", -1.0),
        ("k_th", 0.0),
        ("gravity", float("nan")),
        ("radius", 0.0),
        ("thrust_min", -0.1),
        ("thrust_max", 1.5),
        ("omega_max", [5.0, 5.0]),
        ("omega_max", [5.0, -1.0, 5.0]),
        ("physics_hz", 0),
        ("physics_hz", 30),  # not a multiple of control_hz = 20
        ("control_hz", -20),
        ("k_th", 5.0),  # too weak to hover 1.144 kg
    ],
)
def test_bad_params_name_the_key(params: DroneParams, key: str, value: object) -> None:
    with pytest.raises(ConfigError, match=f"drone.{key}"):
        dataclasses.replace(params, **{key: value})


def test_clip_input(params: DroneParams) -> None:
    u = np.array([[1.7, -9.0, 2.0, 9.0], [-0.3, 0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(clip_input(u, params), [[1.0, -5.0, 2.0, 5.0], [0.0, 0.0, 0.0, 0.0]])


def test_bad_shapes_raise() -> None:
    with pytest.raises(DynamicsError, match="x must have shape"):
        xdot_np(np.zeros((2, 9)), np.zeros((2, 4)), np.ones(2), 9.81)
    with pytest.raises(DynamicsError, match="theta must have shape"):
        rk4_step(np.zeros((2, 10)), np.zeros((2, 4)), np.ones(3), 0.05, 5, 9.81)


# --- NumPy and CasADi are the same model --------------------------------------------------------


def test_xdot_numpy_matches_casadi(params: DroneParams) -> None:
    x, u, theta = random_batch(np.random.default_rng(0), 64)
    xs, us, ths = ca.SX.sym("x", STATE_DIM), ca.SX.sym("u", INPUT_DIM), ca.SX.sym("th", THETA_DIM)
    f = ca.Function("f", [xs, us, ths], [xdot_casadi(xs, us, ths, params.gravity)])
    ref = xdot_np(x, u, theta, params.gravity)
    got = np.array(f.map(len(x))(x.T, u.T, theta.T)).T
    np.testing.assert_allclose(got, ref, atol=1e-9, rtol=0)


def test_step_numpy_matches_casadi(params: DroneParams) -> None:
    x, u, theta = random_batch(np.random.default_rng(1), 64)
    step_fn = casadi_step_function(params.dt, params.substeps, params.gravity)
    ref = rk4_step(x, u, theta, params.dt, params.substeps, params.gravity)
    got = np.array(step_fn.map(len(x))(x.T, u.T, theta.T)).T
    np.testing.assert_allclose(got, ref, atol=1e-9, rtol=0)
    # MX symbols (CasADi Opti) go through the same Function.
    xm = ca.MX.sym("x", STATE_DIM)
    g = ca.Function("g", [xm], [step_fn(xm, u[0], theta[0])])
    np.testing.assert_allclose(np.array(g(x[0])).ravel(), ref[0], atol=1e-9, rtol=0)


def test_theta_broadcasts(params: DroneParams) -> None:
    x, u, _ = random_batch(np.random.default_rng(2), 8)
    shared = rk4_step(x, u, params.theta, params.dt, params.substeps, params.gravity)
    per_row = rk4_step(x, u, np.tile(params.theta, (8, 1)), params.dt, params.substeps, params.gravity)
    np.testing.assert_array_equal(shared, per_row)
    single = step(params, x[3], u[3])
    assert single.shape == (STATE_DIM,)


# --- physics --------------------------------------------------------------------------------------


def test_hover_is_equilibrium(params: DroneParams) -> None:
    x0 = np.stack([hover_state([1.0, -2.0, -1.5], yaw) for yaw in (0.0, 0.7, -2.5)])
    x = x0.copy()
    u = np.tile(hover_input(params), (3, 1))
    for _ in range(int(round(5.0 / params.dt))):
        x = step(params, x, u)
    np.testing.assert_allclose(x, x0, atol=1e-9, rtol=0)


def test_free_fall(params: DroneParams) -> None:
    x = hover_state([0.0, 0.0, -3.0], 0.3)[None]
    x[0, 3:6] = [0.5, -0.2, -1.0]  # initial velocity, m/s
    x0 = x.copy()
    n = 30
    for _ in range(n):
        x = step(params, x, np.zeros((1, 4)))
    t = n * params.dt
    expected = x0[0, :3] + x0[0, 3:6] * t + np.array([0.0, 0.0, 0.5 * params.gravity * t**2])
    np.testing.assert_allclose(x[0, :3], expected, atol=1e-9, rtol=0)
    np.testing.assert_allclose(x[0, 3:6], x0[0, 3:6] + [0.0, 0.0, params.gravity * t], atol=1e-9, rtol=0)


def test_quaternion_stays_unit(params: DroneParams) -> None:
    rng = np.random.default_rng(3)
    x = np.stack([hover_state(rng.normal(size=3), rng.uniform(-np.pi, np.pi)) for _ in range(16)])
    for _ in range(400):
        u = rng.uniform(params.u_min, params.u_max, size=(16, 4))
        x = step(params, x, u)
    np.testing.assert_allclose(np.linalg.norm(x[:, 6:], axis=1), 1.0, atol=1e-12, rtol=0)


def test_yaw_rate_turns_heading(params: DroneParams) -> None:
    rate, n = 1.3, 40  # rad/s for 2 s -> 2.6 rad, inside (-pi, pi]
    x0 = hover_state([0.0, 0.0, -1.0], 0.0)[None]
    x = x0.copy()
    u = np.array([[params.hover_thrust, 0.0, 0.0, rate]])
    for _ in range(n):
        x = step(params, x, u)
    assert yaw_of(x[0, 6:]) == pytest.approx(rate * n * params.dt, abs=1e-9)
    np.testing.assert_allclose(x[0, :6], x0[0, :6], atol=1e-9, rtol=0)  # a level yaw keeps hovering


def test_roll_rate_accelerates_right(params: DroneParams) -> None:
    # Positive roll in FRD lowers the right arm; the tilted thrust pushes the drone towards +y.
    rate, n = 1.0, 6
    x = hover_state([0.0, 0.0, -1.0], 0.0)[None]
    u = np.array([[params.hover_thrust, rate, 0.0, 0.0]])
    for _ in range(n):
        x = step(params, x, u)
    t = n * params.dt
    acc = params.k_th * params.hover_thrust / params.mass
    phi = rate * t
    np.testing.assert_allclose(x[0, 6:], quat_from_axis_angle([1.0, 0.0, 0.0], phi), atol=1e-9)
    assert x[0, 4] > 0 and x[0, 1] > 0
    # Analytic: v_y = a (1 - cos(w t)) / w, v_z = g t - a sin(w t) / w.
    np.testing.assert_allclose(x[0, 4], acc * (1 - np.cos(phi)) / rate, atol=1e-7)
    np.testing.assert_allclose(x[0, 5], params.gravity * t - acc * np.sin(phi) / rate, atol=1e-7)
    assert abs(x[0, 3]) < 1e-12
    # The thrust axis matches geometry's rotation matrix: -z_B leans towards +y.
    assert quat_to_rotmat(x[0, 6:])[1, 2] < 0
