"""A classical semantic-servoing baseline on the same heatmap the policy sees (config group `baseline`).

The comparison the SINGER paper makes is "learned visuomotor policy vs a velocity-controlled semantic
guidance baseline". This controller is that baseline, built from textbook loops on on-board
measurements only (altitude, world velocity, attitude) and the raw semantic frame:

1. perception: the frame is normalised against the highest score seen so far in the flight
   (RunningNormalizer "max", as the policy's runtime), thresholded, and the connected component that
   holds the hottest pixel is the target mask (a second similar object elsewhere is ignored);
2. yaw: a PD loop on the mask centroid's horizontal bearing atan((u - c_x) / f_x) commands the yaw
   rate, so the target is centred; without a mask it turns towards where the target was last seen;
3. forward speed: a constant speed while the target is roughly centred (faded out beyond
   ``align_deg``), tracked by a P loop on the heading-frame velocity that sets the pitch; the same
   loop on the lateral velocity sets the roll, which cancels the sideslip left by turning;
4. altitude hold: thrust = (g + PID(altitude)) / (k_th/m estimate) / (cos roll cos pitch). The
   randomised mass and thrust coefficient move the real hover thrust by up to ~80 % from the nominal
   one, which a PD on the nominal hover thrust leaves as a 1-2 m sag (into the floor from 1 m up).
   So, like an autopilot's hover-thrust estimator (PX4's), the baseline low-pass filters
   k_th/m = (g - dv_z/dt) / (f cos roll cos pitch) from its own last command and the measured
   vertical velocity change (time constant ``thrust_tau_s``), and a small integral term takes the rest;
5. stop: once the mask covers ``stop_fraction`` of the image the drone hovers (latched).

Euler-rate commands become body rates through the ZYX kinematics and are clipped to the drone's
bounds. State is explicit (`BaselineState`), passed in and returned.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import cv2
import numpy as np

from singer_core.control.params import BaselineParams
from singer_core.dynamics import DroneParams
from singer_core.errors import SingerError
from singer_core.geometry import quat_to_euler
from singer_core.perception import NormalizerState, RunningNormalizer
from singer_core.render.camera import CameraParams

__all__ = ["BaselineController", "BaselineParams", "BaselineState", "target_mask"]


@dataclass(frozen=True)
class BaselineState:
    """Per-drone loop state (B drones).

    normalizer: running score range per flight; altitude_ref: [B] m held (NaN before the first step);
    altitude_int: [B] m s integral of the altitude error; bearing: [B] rad of the target at the last
    sighting (NaN: never seen); seen: [B] bool target seen in the latest frame; fill: [B] latest mask
    fraction of the image; stopped: [B] bool hover latched; accel_gain: [B] m/s² per unit thrust, the
    k_th/m estimate; prev_vz: [B] m/s vertical velocity at the last step (NaN before it); prev_lift: [B]
    last command's thrust times cos roll cos pitch; frame_t: [B] s of the latest frame (NaN before it);
    bearing_rate: [B] rad/s of the bearing between the last two frames that saw the target (held between
    frames: perception runs slower than the control loop)
    """

    normalizer: NormalizerState
    altitude_ref: np.ndarray
    altitude_int: np.ndarray
    bearing: np.ndarray
    seen: np.ndarray
    fill: np.ndarray
    stopped: np.ndarray
    accel_gain: np.ndarray
    prev_vz: np.ndarray
    prev_lift: np.ndarray
    frame_t: np.ndarray
    bearing_rate: np.ndarray

    @property
    def batch(self) -> int:
        return int(self.altitude_ref.shape[0])


def target_mask(heat: np.ndarray, threshold: float) -> np.ndarray:
    """heat: [H, W] normalised score in [0, 1] -> [H, W] bool, the above-threshold connected component
    (8-connectivity) that contains the hottest pixel; all False when no pixel reaches the threshold."""
    heat = np.nan_to_num(np.asarray(heat, dtype=np.float32), nan=0.0)
    hot = heat >= threshold
    if not hot.any():
        return hot
    _, labels = cv2.connectedComponents(hot.astype(np.uint8), connectivity=8)
    peak = np.unravel_index(int(np.argmax(heat)), heat.shape)
    return labels == labels[peak]


class BaselineController:
    """The semantic-servoing baseline behind the evaluation's `Controller` protocol (reset / act).

    drone: bounds and the nominal hover thrust (the baseline does not know the randomised θ);
    camera: f_x and c_x turn the mask centroid into a bearing.
    """

    name = "baseline"

    def __init__(self, params: BaselineParams, drone: DroneParams, camera: CameraParams) -> None:
        self.params, self.drone, self.camera = params, drone, camera
        self.normalizer = RunningNormalizer(mode="max")

    def reset(self, batch: int) -> BaselineState:
        """Fresh state for ``batch`` flights (altitude reference latched at the first step)."""
        if batch < 1:
            raise SingerError(f"BaselineController.reset: batch must be >= 1, got {batch}")
        nan = np.full(batch, np.nan)
        return BaselineState(self.normalizer.initialize_state(batch), nan.copy(), np.zeros(batch), nan.copy(),
                             np.zeros(batch, bool), np.zeros(batch), np.zeros(batch, bool),
                             np.full(batch, self.drone.k_th / self.drone.mass), nan.copy(), nan.copy(), nan.copy(),
                             np.zeros(batch))

    # --- perception -----------------------------------------------------------------------------
    def _perceive(self, state: BaselineState, semantic: np.ndarray | None) -> tuple[BaselineState, np.ndarray]:
        """Update the sighting (bearing, fill, seen) from a raw frame [B, H, W]; returns the bearings [B]."""
        if semantic is None:
            return state, np.where(state.seen, state.bearing, np.nan)
        semantic = np.asarray(semantic, dtype=np.float32)
        if semantic.ndim != 3 or semantic.shape[0] != state.batch:
            raise SingerError(f"baseline: semantic frame must be [B={state.batch}, H, W], got {semantic.shape}")
        norm, heat = self.normalizer.normalize(state.normalizer, semantic)
        b, h, w = heat.shape
        bearing_now = np.full(b, np.nan)
        fill = np.zeros(b)
        fx = 0.5 * w / math.tan(math.radians(self.camera.hfov_deg) / 2.0)
        for i in range(b):
            mask = target_mask(heat[i], self.params.mask_threshold)
            count = int(mask.sum())
            fill[i] = count / float(h * w)
            if count >= self.params.min_mask_pixels:
                u = np.nonzero(mask)[1].mean() + 0.5  # pixel centres sit at integer + 0.5
                bearing_now[i] = math.atan((u - 0.5 * w) / fx)
        seen = np.isfinite(bearing_now)
        new = replace(state, normalizer=norm, seen=seen, fill=fill,
                      bearing=np.where(seen, bearing_now, state.bearing),
                      stopped=state.stopped | (seen & (fill >= self.params.stop_fraction)))
        return new, bearing_now

    # --- control --------------------------------------------------------------------------------
    def act(self, state: BaselineState, obs: Mapping[str, np.ndarray]) -> tuple[BaselineState, np.ndarray]:
        """obs: on-board observation (altitude [B] m, velocity [B, 3] world m/s, quat [B, 4] xyzw,
        semantic [B, H, W] raw score, or None between perception updates; t [B] s, optional: the time since
        the start, for the bearing rate across frames) -> (state, u [B, 4] [thrust, ω body rad/s] within the
        drone's bounds)."""
        p, d = self.params, self.drone
        dt = d.dt
        prev_bearing = np.where(state.seen, state.bearing, np.nan)
        semantic = obs.get("semantic")
        state, bearing = self._perceive(state, semantic)
        if semantic is not None:  # a new frame: the bearing rate over the time since the previous one
            t = np.broadcast_to(np.asarray(obs.get("t", 0.0), np.float64), (state.batch,))
            gap = np.where(np.isfinite(state.frame_t) & (t > state.frame_t), t - state.frame_t, dt)
            rate = np.where(np.isfinite(bearing) & np.isfinite(prev_bearing), (bearing - prev_bearing) / gap, 0.0)
            state = replace(state, frame_t=t.copy(), bearing_rate=rate)
        altitude = np.asarray(obs["altitude"], dtype=np.float64).reshape(-1)
        vel = np.asarray(obs["velocity"], dtype=np.float64).reshape(-1, 3)
        roll, pitch, yaw = np.moveaxis(quat_to_euler(np.asarray(obs["quat"], dtype=np.float64)), -1, 0)

        # Yaw: PD on the bearing while the target is seen, a slow turn towards the last bearing otherwise.
        seen = np.isfinite(bearing)
        d_bearing = np.where(seen, state.bearing_rate, 0.0)
        search = p.search_yaw_rate * np.where(np.isfinite(state.bearing), np.sign(state.bearing), 1.0)
        yaw_rate = np.where(seen, p.yaw_kp * np.nan_to_num(bearing) + p.yaw_kd * d_bearing, search)
        yaw_rate = np.clip(yaw_rate, -p.yaw_rate_max, p.yaw_rate_max)

        # Speed: constant towards a centred target, zero when lost or stopped.
        align = np.clip(1.0 - np.abs(np.nan_to_num(bearing)) / math.radians(p.align_deg), 0.0, 1.0)
        v_des = np.where(seen & ~state.stopped, p.forward_speed * align, 0.0)
        c, s = np.cos(yaw), np.sin(yaw)
        v_fwd = c * vel[:, 0] + s * vel[:, 1]
        v_right = -s * vel[:, 0] + c * vel[:, 1]
        a_max = d.gravity * math.tan(math.radians(p.max_tilt_deg))
        a_fwd = np.clip(p.velocity_kp * (v_des - v_fwd), -a_max, a_max)
        a_right = np.clip(-p.lateral_kp * v_right, -a_max, a_max)
        tilt = math.radians(p.max_tilt_deg)
        pitch_des = np.clip(-np.arctan(a_fwd / d.gravity), -tilt, tilt)  # nose down accelerates forward
        roll_des = np.clip(np.arctan(a_right / d.gravity), -tilt, tilt)  # right side down accelerates right

        # Altitude hold: PID on the k_th/m estimate (v_z_dot = g - k_th/m f cos roll cos pitch), tilt-compensated.
        gain = state.accel_gain
        if p.thrust_tau_s > 0:
            known = np.isfinite(state.prev_vz) & (state.prev_lift > 0.05)
            accel_z = (vel[:, 2] - np.nan_to_num(state.prev_vz)) / dt
            nominal = d.k_th / d.mass
            sample = np.clip((d.gravity - accel_z) / np.where(known, state.prev_lift, 1.0), 0.3 * nominal, 3 * nominal)
            gain = np.where(known, gain + min(1.0, dt / p.thrust_tau_s) * (sample - gain), gain)
        ref = np.where(np.isfinite(state.altitude_ref), state.altitude_ref, altitude)
        err = ref - altitude
        integral = np.clip(state.altitude_int + err * dt, -p.altitude_i_max, p.altitude_i_max)
        a_up = p.altitude_kp * err + p.altitude_kd * vel[:, 2] + p.altitude_ki * integral  # climb rate = -v_z
        cos_tilt = np.maximum(np.cos(roll) * np.cos(pitch), 0.5)
        thrust = (d.gravity + a_up) / gain / cos_tilt

        # Euler rates -> body rates (ZYX kinematics), then the drone's bounds.
        roll_rate = p.attitude_kp * (roll_des - roll)
        pitch_rate = p.attitude_kp * (pitch_des - pitch)
        omega = np.stack([
            roll_rate - yaw_rate * np.sin(pitch),
            pitch_rate * np.cos(roll) + yaw_rate * np.sin(roll) * np.cos(pitch),
            -pitch_rate * np.sin(roll) + yaw_rate * np.cos(roll) * np.cos(pitch),
        ], axis=1)
        u = np.clip(np.concatenate([thrust[:, None], omega], axis=1), d.u_min, d.u_max)
        return replace(state, altitude_ref=ref, altitude_int=integral, accel_gain=gain, prev_vz=vel[:, 2].copy(),
                       prev_lift=u[:, 0] * np.cos(roll) * np.cos(pitch)), u
