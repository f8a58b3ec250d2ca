"""The semantic-servoing baseline: mask selection, steering signs, stopping, altitude hold, bounds."""

from __future__ import annotations

import numpy as np
import pytest

from singer_core.control.baseline import BaselineController, BaselineParams, target_mask
from singer_core.dynamics import DroneParams, step
from singer_core.errors import ConfigError
from singer_core.geometry import quat_from_euler
from singer_core.render.camera import CameraParams
from tests.configs import load_group

DRONE = DroneParams(mass=1.144, k_th=1.144 * 9.81 / 0.41, gravity=9.81, thrust_min=0.0, thrust_max=1.0,
                    omega_max=[5.0, 5.0, 5.0], radius=0.2, physics_hz=100, control_hz=20)
CAMERA = CameraParams(width=32, height=18, hfov_deg=82.4, near=0.05, far=50.0)
H, W = CAMERA.height, CAMERA.width


def frame(cols: slice, rows: slice = slice(7, 11), value: float = 1.0) -> np.ndarray:
    f = np.zeros((H, W), np.float32)
    f[rows, cols] = value
    return f


def obs(semantic: np.ndarray, altitude: float = 1.0, v: tuple = (0.0, 0.0, 0.0), yaw: float = 0.0,
        t: float = 0.0) -> dict:
    b = semantic.shape[0]
    return {"t": np.full(b, t), "altitude": np.full(b, altitude), "velocity": np.tile(v, (b, 1)).astype(float),
            "quat": np.tile(quat_from_euler(0.0, 0.0, yaw), (b, 1)), "semantic": semantic,
            "image": np.zeros((b, 3, H, W), np.uint8)}


def test_mask_is_the_component_with_the_hottest_pixel():
    heat = np.zeros((H, W), np.float32)
    heat[2:5, 2:5] = 0.9     # a similar object (above threshold, not the best)
    heat[10:14, 20:26] = 1.0  # the query
    mask = target_mask(heat, 0.8)
    assert mask[12, 22] and not mask[3, 3]
    assert mask.sum() == 24
    assert not target_mask(np.full((H, W), 0.5, np.float32), 0.8).any()


def test_yaw_rate_turns_towards_the_target_and_flies_forward_when_centred():
    ctrl = BaselineController(BaselineParams(), DRONE, CAMERA)
    right, left, centre = frame(slice(26, 30)), frame(slice(2, 6)), frame(slice(15, 17))
    state = ctrl.reset(3)
    state, u = ctrl.act(state, obs(np.stack([right, left, centre])))
    assert u[0, 3] > 0.3 and u[1, 3] < -0.3  # FRD: positive yaw rate turns the nose right
    assert abs(u[2, 3]) < 0.05
    assert u[2, 2] < 0  # centred target: pitch nose-down to accelerate forward
    assert u[0, 2] > u[2, 2]  # an off-centre target gets less forward pitch (speed fades with bearing)
    assert state.seen.all() and not state.stopped.any()


def test_stops_when_the_mask_fills_the_image_and_brakes():
    params = BaselineParams(stop_fraction=0.3)
    ctrl = BaselineController(params, DRONE, CAMERA)
    big = frame(slice(4, 28), rows=slice(2, 16))  # 336 / 576 px = 58 %
    state = ctrl.reset(1)
    state, u = ctrl.act(state, obs(big[None], v=(1.0, 0.0, 0.0)))
    assert state.stopped[0] and state.fill[0] > 0.3
    assert u[0, 2] > 0  # moving forward at 1 m/s: nose up to brake
    # latched: a smaller mask later does not restart the approach
    state, u = ctrl.act(state, obs(frame(slice(15, 17))[None], v=(0.0, 0.0, 0.0), t=0.05))
    assert state.stopped[0] and abs(u[0, 2]) < 1e-6


def test_without_a_target_it_searches_towards_the_last_bearing():
    ctrl = BaselineController(BaselineParams(), DRONE, CAMERA)
    state = ctrl.reset(1)
    state, _ = ctrl.act(state, obs(frame(slice(2, 5))[None]))  # seen on the left
    state, u = ctrl.act(state, obs(np.zeros((1, H, W), np.float32), t=0.05))
    assert not state.seen[0]
    assert u[0, 3] == pytest.approx(-BaselineParams().search_yaw_rate)
    assert abs(u[0, 2]) < 1e-6  # no forward command while lost


def test_commands_stay_within_the_drones_bounds():
    rng = np.random.default_rng(0)
    ctrl = BaselineController(BaselineParams(yaw_kp=50.0, attitude_kp=80.0, yaw_rate_max=20.0), DRONE, CAMERA)
    state = ctrl.reset(16)
    for k in range(5):
        o = obs(rng.random((16, H, W)).astype(np.float32), t=0.05 * k)
        o["altitude"] = rng.uniform(-3, 5, 16)
        o["velocity"] = rng.normal(0, 5, (16, 3))
        o["quat"] = quat_from_euler(*rng.normal(0, 0.6, (3, 16)))
        state, u = ctrl.act(state, o)
        assert np.all(u >= DRONE.u_min - 1e-12) and np.all(u <= DRONE.u_max + 1e-12)


def test_altitude_hold_survives_randomised_mass_and_thrust_coefficient():
    """Heavy drone with weak motors: real hover thrust 0.41 * 1.3 / 0.7 = 0.76 vs the nominal 0.41."""
    ctrl = BaselineController(BaselineParams(), DRONE, CAMERA)
    theta = DRONE.theta * np.array([[1.3, 0.7], [0.7, 1.3]])
    x = np.zeros((2, 10))
    x[:, 2], x[:, 9] = -1.0, 1.0
    state = ctrl.reset(2)
    lowest = np.zeros(2)
    for k in range(100):  # 5 s, target never seen (the baseline turns in place)
        o = obs(np.zeros((2, H, W), np.float32), altitude=0.0, t=0.05 * k)
        o["altitude"], o["velocity"], o["quat"] = -x[:, 2], x[:, 3:6], x[:, 6:10]
        state, u = ctrl.act(state, o)
        x = step(DRONE, x, u, theta)
        lowest = np.maximum(lowest, np.abs(x[:, 2] + 1.0))
    assert np.all(lowest < 0.2), lowest  # never sags or balloons by 20 cm (indoor bounds keep 0.4 m)
    np.testing.assert_allclose(x[:, 2], -1.0, atol=0.05)
    np.testing.assert_allclose(state.accel_gain, theta[:, 1] / theta[:, 0], rtol=0.05)


def test_params_validate_and_yaml_loads():
    with pytest.raises(ConfigError, match="baseline.stop_fraction"):
        BaselineParams(stop_fraction=0.0)
    with pytest.raises(ConfigError, match="baseline.mask_threshold"):
        BaselineParams(mask_threshold=1.5)
    params = load_group(BaselineParams, "baseline/default")
    assert isinstance(params, BaselineParams) and params == BaselineParams()
