"""SINGER's 10-state semi-kinematic quadrotor, defined once and evaluated in NumPy and CasADi.

State  x = [p (3) world m, v (3) world m/s, q (4) xyzw body->world]            -> STATE_DIM = 10
Input  u = [f normalised collective thrust in [0, 1], omega (3) body FRD rad/s] -> INPUT_DIM = 4
Params theta = [m kg, k_th N (thrust at f = 1)]                                -> THETA_DIM = 2

    p_dot = v
    v_dot = g z_W - (k_th f / m) z_B        z_B = R(q) e_z; world z down, so thrust lifts along -z
    q_dot = 1/2 q ⊗ [omega, 0]

The right-hand side (`_xdot`) and the RK4 integrator (`_rk4`) are written once against a tiny ops
adaptor (unpack components, stack them, sqrt), so the NumPy simulator and the CasADi MPC integrate
exactly the same expression; the tests check they agree to 1e-9.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np

from singer_core.dynamics.params import DroneParams
from singer_core.errors import SingerError
from singer_core.geometry import quat_from_euler

STATE_DIM = 10
INPUT_DIM = 4
THETA_DIM = 2

Array = np.ndarray


class DynamicsError(SingerError):
    """An array handed to the dynamics has the wrong shape."""


# ----------------------------------------------------------------------------------------------
# The model, written once
# ----------------------------------------------------------------------------------------------


class _NumpyOps:
    """Components along the last axis of batched arrays."""

    sqrt = staticmethod(np.sqrt)

    @staticmethod
    def unpack(a: Array) -> list[Array]:
        return [a[..., i] for i in range(a.shape[-1])]

    @staticmethod
    def stack(parts: Sequence[Array]) -> Array:
        return np.stack(np.broadcast_arrays(*parts), axis=-1)


class _CasadiOps:
    """Components of a CasADi column vector (SX, MX or DM)."""

    sqrt = staticmethod(ca.sqrt)

    @staticmethod
    def unpack(a: Any) -> list[Any]:
        return [a[i] for i in range(a.shape[0])]

    @staticmethod
    def stack(parts: Sequence[Any]) -> Any:
        return ca.vertcat(*parts)


def _xdot(x: Any, u: Any, theta: Any, gravity: float, ops: Any) -> Any:
    """The model's right-hand side on either backend (see the module docstring)."""
    _, _, _, vx, vy, vz, qx, qy, qz, qw = ops.unpack(x)
    f, wx, wy, wz = ops.unpack(u)
    mass, k_th = ops.unpack(theta)
    # z_B = third column of R(q), divided by |q|² so it stays a unit vector between renormalisations.
    n2 = qx * qx + qy * qy + qz * qz + qw * qw
    zbx = 2.0 * (qx * qz + qy * qw) / n2
    zby = 2.0 * (qy * qz - qx * qw) / n2
    zbz = (qw * qw - qx * qx - qy * qy + qz * qz) / n2
    acc = k_th * f / mass
    return ops.stack(
        [
            vx,
            vy,
            vz,
            -acc * zbx,
            -acc * zby,
            gravity - acc * zbz,
            # 1/2 q ⊗ [omega, 0] (Hamilton, xyzw)
            0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy + qz * wx - qx * wz),
            0.5 * (qw * wz + qx * wy - qy * wx),
            -0.5 * (qx * wx + qy * wy + qz * wz),
        ]
    )


def _normalize_quat(x: Any, ops: Any) -> Any:
    """Rescale the quaternion part of x to unit norm."""
    parts = ops.unpack(x)
    q = parts[6:10]
    norm = ops.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return ops.stack(parts[:6] + [c / norm for c in q])


def _rk4(rhs: Callable[[Any], Any], x: Any, dt: float, substeps: int, ops: Any) -> Any:
    """`substeps` classic RK4 steps of x_dot = rhs(x) over dt, renormalising q after each."""
    h = dt / substeps
    for _ in range(substeps):
        k1 = rhs(x)
        k2 = rhs(x + (0.5 * h) * k1)
        k3 = rhs(x + (0.5 * h) * k2)
        k4 = rhs(x + h * k3)
        x = _normalize_quat(x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4), ops)
    return x


# ----------------------------------------------------------------------------------------------
# NumPy (batched) and CasADi (symbolic) front ends
# ----------------------------------------------------------------------------------------------


def _as_last(name: str, a: Any, dim: int) -> Array:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 0 or a.shape[-1] != dim:
        raise DynamicsError(f"dynamics: {name} must have shape [..., {dim}], got {a.shape}; check the caller")
    return a


def xdot_np(x: Array, u: Array, theta: Array, gravity: float) -> Array:
    """State derivative. x: [B, 10], u: [B, 4], theta: [B, 2] or [2] (leading dims broadcast) -> [B, 10]."""
    x = _as_last("x", x, STATE_DIM)
    u = _as_last("u", u, INPUT_DIM)
    theta = _as_last("theta", theta, THETA_DIM)
    return _xdot(x, u, theta, float(gravity), _NumpyOps)


def xdot_casadi(x: Any, u: Any, theta: Any, gravity: float) -> Any:
    """State derivative on CasADi column vectors x [10], u [4], theta [2] (SX or MX) -> [10]."""
    return _xdot(x, u, theta, float(gravity), _CasadiOps)


def rk4_step(x: Array, u: Array, theta: Array, dt: float, substeps: int, gravity: float) -> Array:
    """Advance x: [B, 10] by dt s holding u: [B, 4] constant, with `substeps` RK4 substeps.

    theta: [B, 2] or [2]. The quaternion is renormalised after each substep. Returns [B, 10].
    """
    x = _as_last("x", x, STATE_DIM)
    u = _as_last("u", u, INPUT_DIM)
    theta = _as_last("theta", theta, THETA_DIM)
    g = float(gravity)
    return _rk4(lambda s: _xdot(s, u, theta, g, _NumpyOps), x, float(dt), int(substeps), _NumpyOps)


def casadi_step_function(dt: float, substeps: int, gravity: float) -> ca.Function:
    """CasADi Function F(x [10], u [4], theta [2]) -> x_next [10]: the same RK4 step as `rk4_step`."""
    x = ca.SX.sym("x", STATE_DIM)
    u = ca.SX.sym("u", INPUT_DIM)
    theta = ca.SX.sym("theta", THETA_DIM)
    g = float(gravity)
    x_next = _rk4(lambda s: _xdot(s, u, theta, g, _CasadiOps), x, float(dt), int(substeps), _CasadiOps)
    return ca.Function("F", [x, u, theta], [x_next], ["x", "u", "theta"], ["x_next"])


# ----------------------------------------------------------------------------------------------
# Helpers for the simulator
# ----------------------------------------------------------------------------------------------


def clip_input(u: Array, params: DroneParams) -> Array:
    """Clip u: [..., 4] to the drone's box bounds [u_min, u_max]."""
    u = _as_last("u", u, INPUT_DIM)
    return np.clip(u, params.u_min, params.u_max)


def hover_state(position: Array, yaw: float = 0.0) -> Array:
    """Level, motionless state at position: [3] world m with heading yaw (rad about +z_W) -> x: [10]."""
    position = np.asarray(position, dtype=np.float64).reshape(3)
    q = quat_from_euler(0.0, 0.0, float(yaw))
    return np.concatenate([position, np.zeros(3), q])


def hover_input(params: DroneParams) -> Array:
    """u: [4] that holds a level drone still: [hover_thrust, 0, 0, 0]."""
    return np.array([params.hover_thrust, 0.0, 0.0, 0.0])


def step(params: DroneParams, x: Array, u: Array, theta: Array | None = None) -> Array:
    """One control period: clip u to the bounds, then RK4 over params.dt with params.substeps.

    x: [B, 10], u: [B, 4], theta: [B, 2] or [2] (default: the nominal params.theta). Returns [B, 10].
    """
    theta = params.theta if theta is None else theta
    return rk4_step(x, clip_input(u, params), theta, params.dt, params.substeps, params.gravity)
