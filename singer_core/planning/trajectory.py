"""Trajectory shaping: an RRT* branch becomes a smooth, dynamically consistent reference for the MPC.

Pipeline (all SI, world z down, quaternions xyzw):

1. geometry: a natural CubicSpline through the waypoints, parameterised by chord length, then
   re-parameterised by true arc length s on a fine grid (curvature kappa(s) from the spline);
2. timing: the fastest speed profile v(s) that starts and ends at rest and keeps v <= v_max and the
   total acceleration |a_t t + v^2 kappa n| <= a_max (a forward/backward pass on v(s)^2), smoothed
   in time with a Hann kernel so that jerk (hence body rates) stays finite, then uniformly dilated
   until every bound holds again (dilating time by c divides speeds by c and accelerations by c^2);
3. yaw: along the path tangent at first, blended (smoothstep over an arc-length fraction) into
   looking at the object centroid, with the blend offset unwrapped so the turn is continuous;
4. flatness: thrust vector t = g z_W - a, z_B = t/|t|, x_B from yaw, R = [x_B y_B z_B];
   normalised thrust f = m |t| / k_th taken at the midpoint of each control period, and body rates
   omega_k = 2 log(q_k^-1 q_(k+1)) / dt, which is exactly the rotation a zero-order-held omega
   produces under q_dot = 1/2 q (x) [omega, 0]. So integrating u_ref reproduces x_ref to O(dt^3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from singer_core.dynamics.params import DroneParams
from singer_core.errors import SingerError
from singer_core.geometry import quat_conj, quat_from_rotmat, quat_mul
from singer_core.planning.params import TrajectoryParams

__all__ = ["Trajectory", "TrajectoryError", "TrajectoryParams", "hold_trajectory", "shape_trajectory"]

Array = np.ndarray


class TrajectoryError(SingerError):
    """A waypoint path cannot be turned into a feasible trajectory."""


@dataclass(frozen=True)
class Trajectory:
    """A reference sampled at the control rate; T samples, the last one at rest at the goal (the first one
    too, unless it was shaped from a moving start, see `shape_trajectory`'s v0).

    t: [T] s from 0 in steps of dt; position, velocity, acceleration: [T, 3] world m, m/s, m/s²;
    yaw: [T] rad (unwrapped); quat: [T, 4] xyzw body->world (sign-continuous);
    collective_acc: [T] m/s², |g z_W - a| over each control period (mass-free thrust);
    body_rates: [T, 3] rad/s body FRD held over [t_k, t_k+1); arc_length: [T] m along the spline;
    mass, k_th: the drone the trajectory was shaped for (nominal normalised thrust).
    """

    t: Array
    position: Array
    velocity: Array
    acceleration: Array
    yaw: Array
    quat: Array
    collective_acc: Array
    body_rates: Array
    arc_length: Array
    mass: float
    k_th: float

    @property
    def dt(self) -> float:
        """Control period in s."""
        return float(self.t[1] - self.t[0]) if len(self.t) > 1 else 0.0

    @property
    def duration(self) -> float:
        """Time of the last sample in s."""
        return float(self.t[-1])

    @property
    def x_ref(self) -> Array:
        """[T, 10] reference states [p, v, q]."""
        return np.concatenate([self.position, self.velocity, self.quat], axis=1)

    def inputs(self, theta: Array | None = None) -> Array:
        """[T, 4] reference inputs [f, omega] for model parameters theta = [mass kg, k_th N].

        Normalised thrust is f = mass |t| / k_th, so a randomised drone gets the thrust it needs for the
        same motion; theta None uses the drone the trajectory was shaped for.
        """
        mass, k_th = (self.mass, self.k_th) if theta is None else (float(theta[0]), float(theta[1]))
        return np.concatenate([(mass / k_th * self.collective_acc)[:, None], self.body_rates], axis=1)

    @property
    def u_ref(self) -> Array:
        """[T, 4] nominal reference inputs (see `inputs`)."""
        return self.inputs()

    def window(self, k: int, horizon: int, theta: Array | None = None) -> tuple[Array, Array]:
        """References for an MPC solve at sample k: x_ref [horizon+1, 10], u_ref [horizon, 4].

        Samples past the end repeat the final (hover-at-goal) state and input.
        """
        idx = np.minimum(np.arange(k, k + horizon + 1), len(self.t) - 1)
        return self.x_ref[idx], self.inputs(theta)[idx[:-1]]


# ----------------------------------------------------------------------------------------------
# Geometry and timing
# ----------------------------------------------------------------------------------------------


def _validate_path(path: Array, centroid: Array) -> tuple[Array, Array]:
    path = np.asarray(path, dtype=np.float64)
    centroid = np.asarray(centroid, dtype=np.float64)
    if path.ndim != 2 or path.shape[1] != 3 or len(path) < 2 or not np.all(np.isfinite(path)):
        raise TrajectoryError(
            f"trajectory: path must be a finite [k >= 2, 3] array of waypoints, got shape {path.shape}"
        )
    if centroid.shape != (3,) or not np.all(np.isfinite(centroid)):
        raise TrajectoryError(f"trajectory: centroid must be a finite [3] point, got shape {centroid.shape}")
    keep = np.r_[True, np.linalg.norm(np.diff(path, axis=0), axis=1) > 1e-6]
    path = path[keep]
    if len(path) < 2:
        raise TrajectoryError("trajectory: all waypoints coincide; the branch has zero length")
    return path, centroid


class _ArcSpline:
    """p(s) on true arc length s in [0, length]: position, unit tangent and curvature vector.

    start_tangent: [3] unit vector the path leaves its first waypoint along (a drone already moving),
    or None for a natural end there."""

    def __init__(self, path: Array, arc_step: float, start_tangent: Array | None = None) -> None:
        chord = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]
        bc = "natural" if start_tangent is None else ((1, np.asarray(start_tangent, np.float64)), (2, np.zeros(3)))
        self.spline = CubicSpline(chord, path, bc_type=bc)
        sigma = np.linspace(0.0, chord[-1], max(int(np.ceil(chord[-1] / arc_step)) * 4, 64) + 1)
        speed = np.linalg.norm(self.spline(sigma, 1), axis=1)
        self.sigma_grid = sigma
        self.s_grid = np.r_[0.0, np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(sigma))]
        self.length = float(self.s_grid[-1])

    def eval(self, s: Array) -> tuple[Array, Array, Array]:
        """s: [n] m -> position [n, 3], tangent dp/ds [n, 3], curvature vector d²p/ds² [n, 3]."""
        sigma = np.interp(np.clip(s, 0.0, self.length), self.s_grid, self.sigma_grid)
        d1, d2 = self.spline(sigma, 1), self.spline(sigma, 2)
        speed = np.linalg.norm(d1, axis=1, keepdims=True)
        tangent = d1 / speed
        normal_part = d2 - np.sum(d2 * tangent, axis=1, keepdims=True) * tangent
        return self.spline(sigma), tangent, normal_part / speed**2


def _speed_profile(kappa: Array, ds: float, v_max: float, a_max: float, v_start: float = 0.0) -> Array:
    """Fastest v(s) from v_start (0: rest) to rest with v <= v_max and |tangential + centripetal accel| <= a_max.
    A start speed the bounds or the remaining length cannot brake from is lowered to what they allow.

    The passes are a recurrence (each step's tangential budget depends on the speed just reached), so they loop, on
    Python floats rather than numpy scalars (the same IEEE operations: `**` is C pow either way), and skip the budget
    where the speed cannot rise anyway (v2[i] <= v2[j]: the min keeps v2[i] whatever the budget): bit for bit the
    plain loop's result, several times faster.
    """
    v_cap2 = np.minimum(v_max**2, a_max / np.maximum(kappa, 1e-9))
    v2 = v_cap2.tolist()
    k = np.asarray(kappa, dtype=np.float64).tolist()
    a2, step = float(a_max) ** 2, 2.0 * float(ds)  # 2 a_t ds == (2 ds) a_t exactly: doubling never rounds
    v2[0] = min(float(v_start) ** 2, v2[0])
    v2[-1] = 0.0
    n = len(v2)
    for order in (range(1, n), range(n - 2, -1, -1)):  # forward, then backward pass
        forward = order.step == 1
        for i in order:
            j = i - 1 if forward else i + 1
            vj = v2[j]
            if v2[i] <= vj:
                continue
            a_t = math.sqrt(max(a2 - (k[j] * vj) ** 2, 0.0))
            reach = vj + step * a_t
            if reach < v2[i]:
                v2[i] = reach
    return np.sqrt(np.asarray(v2))


def _time_law(arc: _ArcSpline, params: TrajectoryParams, h: float, v_start: float = 0.0) -> CubicSpline:
    """s(t) as a C² spline: from rest (or from v_start m/s) to rest, bounded, smoothed in time; sampled on a
    grid of step h s. From rest the law keeps the smoothed run-up before t = 0 (the drone starts at rest);
    moving, the speed before t = 0 is held at the start speed and the law starts at t = 0, at that speed."""
    n = max(int(np.ceil(arc.length / params.arc_step)), 2)
    s = np.linspace(0.0, arc.length, n + 1)
    kappa = np.linalg.norm(arc.eval(s)[2], axis=1)
    v = _speed_profile(kappa, arc.length / n, params.v_max, params.a_max, v_start)
    if params.a_stop > 0:  # the gentler final stop; the envelope only lowers speeds, so the bounds still hold
        v = np.minimum(v, np.sqrt(2.0 * params.a_stop * (arc.length - s)))
    t = np.r_[0.0, np.cumsum(2.0 * np.diff(s) / (v[1:] + v[:-1]))]
    half = max(int(round(0.5 * params.smoothing_s / h)), 1)
    tau = np.arange(-2 * half, int(np.ceil(t[-1] / h)) + 2 * half + 1) * h
    sdot = np.interp(tau, t, v, left=float(v[0]), right=0.0)
    kernel = np.hanning(2 * half + 3)[1:-1]
    lo = half if v[0] == 0.0 else 2 * half
    sdot = np.convolve(sdot, kernel / kernel.sum(), mode="same")[lo:-half]  # at rest at the end (and the start)
    s_t = np.r_[0.0, np.cumsum(0.5 * (sdot[1:] + sdot[:-1]) * h)]
    scale = arc.length / s_t[-1]
    bc = "clamped" if v[0] == 0.0 else ((1, float(sdot[0] * scale)), (1, 0.0))
    return CubicSpline(tau[lo:-half] - tau[lo], s_t * scale, bc_type=bc)


# ----------------------------------------------------------------------------------------------
# Flatness
# ----------------------------------------------------------------------------------------------


def _smoothstep(x: Array) -> Array:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _hold_last_valid(angle: Array, valid: Array) -> Array:
    """Replace angle[i] where not valid[i] by the last valid one before it (the first valid one at the start)."""
    if np.all(valid) or not np.any(valid):
        return angle
    good = np.flatnonzero(valid)
    return angle[good[np.clip(np.searchsorted(good, np.arange(len(angle)), side="right") - 1, 0, len(good) - 1)]]


def _yaw(s_frac: Array, position: Array, tangent: Array, centroid: Array, params: TrajectoryParams) -> Array:
    """[n] yaw: path heading blended into the heading that looks at the centroid, continuous (unwrapped)."""
    along = np.arctan2(tangent[:, 1], tangent[:, 0])
    along = np.unwrap(_hold_last_valid(along, np.linalg.norm(tangent[:, :2], axis=1) > 1e-6))  # vertical: hold
    to_obj = centroid[None, :2] - position[:, :2]
    look = _hold_last_valid(np.arctan2(to_obj[:, 1], to_obj[:, 0]), np.linalg.norm(to_obj, axis=1) > 1e-3)
    diff = np.unwrap(look - along)
    width = params.yaw_blend_end - params.yaw_blend_start
    if width <= 0:
        w = (s_frac >= params.yaw_blend_start).astype(float)
    else:
        w = _smoothstep((s_frac - params.yaw_blend_start) / width)
    start = min(int(np.searchsorted(s_frac, params.yaw_blend_start)), len(diff) - 1)
    diff -= 2.0 * np.pi * np.round(diff[start] / (2.0 * np.pi))  # the shorter way round when the turn begins
    return along + w * diff


def _attitude(acc: Array, yaw: Array, gravity: float) -> Array:
    """acc: [n, 3] world m/s², yaw: [n] rad -> quat [n, 4] xyzw body->world, sign-continuous."""
    thrust = np.array([0.0, 0.0, gravity]) - acc
    norm = np.linalg.norm(thrust, axis=1)
    if np.any(norm < 0.1 * gravity):
        raise TrajectoryError(
            f"trajectory: commanded acceleration nearly cancels gravity (|t| = {norm.min():.3f} m/s²); "
            "lower trajectory.a_max"
        )
    z_b = thrust / norm[:, None]
    x_c = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
    y_b = np.cross(z_b, x_c)
    y_b /= np.linalg.norm(y_b, axis=1, keepdims=True)
    x_b = np.cross(y_b, z_b)
    quat = quat_from_rotmat(np.stack([x_b, y_b, z_b], axis=2))
    flip = np.cumprod(np.where(np.sum(quat[1:] * quat[:-1], axis=1) < 0.0, -1.0, 1.0))
    quat[1:] *= flip[:, None]
    return quat


def _body_rates(quat: Array, dt: float) -> Array:
    """[n, 4] -> [n, 3] rad/s: omega_k = 2 log(q_k^-1 q_k+1) / dt; the last (at rest) is 0."""
    rel = quat_mul(quat_conj(quat[:-1]), quat[1:])
    rel *= np.where(rel[:, 3:] < 0.0, -1.0, 1.0)
    vec_norm = np.linalg.norm(rel[:, :3], axis=1, keepdims=True)
    angle = 2.0 * np.arctan2(vec_norm, rel[:, 3:])
    axis = rel[:, :3] / np.maximum(vec_norm, 1e-300)
    return np.concatenate([axis * angle / dt, np.zeros((1, 3))], axis=0)


def _sample(arc: _ArcSpline, law: CubicSpline, dilation: float, t: Array) -> tuple[Array, ...]:
    """position, velocity, acceleration, tangent [n, 3] and arc length [n] at times t [n] s.

    The time law is dilated by `dilation`: s(t) = law(t / dilation); at rest outside the law's span.
    """
    tau = np.asarray(t, dtype=np.float64) / dilation
    inside = (tau >= 0.0) & (tau <= law.x[-1])
    tau = np.clip(tau, 0.0, law.x[-1])
    s = np.clip(law(tau), 0.0, arc.length)
    sd = np.where(inside, law(tau, 1), 0.0) / dilation
    sdd = np.where(inside, law(tau, 2), 0.0) / dilation**2
    pos, tangent, curv = arc.eval(s)
    vel = tangent * sd[:, None]
    acc = curv * (sd**2)[:, None] + tangent * sdd[:, None]
    return pos, vel, acc, tangent, s


def _start_motion(path: Array, v0: Array | None) -> tuple[Array | None, float]:
    """(start tangent [3] or None, start speed m/s) for a drone at path[0] moving at v0 [3] world m/s.

    Moving towards the path (a positive component along its first chord), the path leaves along v0 at
    |v0|; at rest, or moving away (the drone must brake and turn first, which the MPC does), from rest.
    """
    if v0 is None:
        return None, 0.0
    v0 = np.asarray(v0, dtype=np.float64).reshape(-1)
    if v0.shape != (3,) or not np.all(np.isfinite(v0)):
        raise TrajectoryError(f"trajectory: v0 must be a finite [3] velocity (world m/s), got {v0.tolist()}")
    speed = float(np.linalg.norm(v0))
    if speed < 1e-3 or float(v0 @ (path[1] - path[0])) <= 0.0:
        return None, 0.0
    return v0 / speed, speed


def shape_trajectory(path: Array, centroid: Array, params: TrajectoryParams, drone: DroneParams,
                     v0: Array | None = None) -> Trajectory:
    """Turn a branch into a reference at the drone's control rate.

    path: [k, 3] world m, flight order (leaf first, goal last); centroid: [3] world m of the queried
    object. The time law is dilated until speed, acceleration and body-rate bounds hold.
    v0: [3] world m/s, the velocity of a drone already at path[0] (re-planning in flight, relabelling a
    visited state): the reference then leaves along v0 at |v0| (capped by the bounds and by what the
    remaining length can brake from, and divided by the dilation, if any) instead of starting at rest.
    None (the default) shapes a rest-to-rest branch exactly as before.
    """
    path, centroid = _validate_path(path, centroid)
    dt = drone.dt
    start_tangent, v_start = _start_motion(path, v0)
    arc = _ArcSpline(path, params.arc_step, start_tangent)
    law = _time_law(arc, params, dt / 10.0, v_start)
    _, vel, acc, _, _ = _sample(arc, law, 1.0, np.arange(0.0, law.x[-1] + dt, dt / 10.0))
    speed, accel = np.linalg.norm(vel, axis=1).max(), np.linalg.norm(acc, axis=1).max()
    dilation = max(1.0, speed / params.v_max, math.sqrt(accel / params.a_max))  # smoothing may overshoot a little
    rate_cap = params.rate_margin * np.asarray(drone.omega_max, dtype=np.float64)
    for _ in range(12):
        t = np.arange(int(np.ceil(law.x[-1] * dilation / dt)) + 1) * dt
        pos, vel, acc, tangent, s = _sample(arc, law, dilation, t)
        acc_mid = _sample(arc, law, dilation, t + 0.5 * dt)[2]
        yaw = _yaw(s / arc.length, pos, tangent, centroid, params)
        quat = _attitude(acc, yaw, drone.gravity)
        rates = _body_rates(quat, dt)
        excess = float(np.max(np.abs(rates) / rate_cap))
        if excess <= 1.0:
            break
        dilation *= min(max(excess, 1.05), 2.0)  # slower: yaw rates scale 1/c, tilt rates ~1/c^3
    else:
        raise TrajectoryError(
            f"trajectory: body rates exceed {params.rate_margin} x drone.omega_max even after slowing down "
            f"{dilation:.1f}x; the branch has a kink or the yaw blend is too short (trajectory.yaw_blend_*)"
        )
    collective = np.linalg.norm(np.array([0.0, 0.0, drone.gravity]) - acc_mid, axis=1)
    f = drone.mass * collective / drone.k_th
    if f.min() < drone.thrust_min or f.max() > drone.thrust_max:
        raise TrajectoryError(
            f"trajectory: reference thrust {f.min():.3f}..{f.max():.3f} leaves the drone's thrust bounds "
            f"[{drone.thrust_min}, {drone.thrust_max}]; lower trajectory.a_max"
        )
    return Trajectory(
        t=t,
        position=pos,
        velocity=vel,
        acceleration=acc,
        yaw=yaw,
        quat=quat,
        collective_acc=collective,
        body_rates=rates,
        arc_length=s,
        mass=drone.mass,
        k_th=drone.k_th,
    )


def hold_trajectory(position: Array, centroid: Array, drone: DroneParams, duration: float) -> Trajectory:
    """A reference that hovers at position [3] world m looking at centroid [3] for duration s: what the
    expert tracks once it is at the goal (a branch of one point cannot be shaped)."""
    position, centroid = np.asarray(position, np.float64), np.asarray(centroid, np.float64)
    n = max(int(np.ceil(duration / drone.dt)), 1) + 1
    to_obj = centroid[:2] - position[:2]
    yaw = math.atan2(to_obj[1], to_obj[0]) if np.linalg.norm(to_obj) > 1e-3 else 0.0
    zeros = np.zeros((n, 3))
    quat = _attitude(zeros, np.full(n, yaw), drone.gravity)
    return Trajectory(t=np.arange(n) * drone.dt, position=np.tile(position, (n, 1)), velocity=zeros, acceleration=zeros,
                      yaw=np.full(n, yaw), quat=quat, collective_acc=np.full(n, drone.gravity), body_rates=zeros.copy(),
                      arc_length=np.zeros(n), mass=drone.mass, k_th=drone.k_th)
