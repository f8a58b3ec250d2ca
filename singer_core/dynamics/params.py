"""`DroneParams` (config group `drone`), apart from the model so that composing the config imports no CasADi."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from singer_core.errors import ConfigError

Array = np.ndarray


@dataclass(frozen=True)
class DroneParams:
    """Physical and timing parameters of the drone (config group `drone`).

    mass: kg
    k_th: N, collective thrust at normalised thrust f = 1
    gravity: m/s², acts along +z_W (world z down)
    thrust_min, thrust_max: normalised thrust bounds in [0, 1]
    omega_max: [3] body-rate bounds (roll, pitch, yaw) in rad/s, symmetric: |omega_i| <= omega_max[i]
    radius: m, radius of the collision sphere around the body centre
    physics_hz: integration rate (Hz); an integer multiple of control_hz
    control_hz: rate at which inputs change (zero-order hold), Hz
    """

    mass: float
    k_th: float
    gravity: float
    thrust_min: float
    thrust_max: float
    omega_max: list[float]
    radius: float
    physics_hz: int
    control_hz: int

    def __post_init__(self) -> None:
        for key in ("mass", "k_th", "gravity", "radius"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"drone.{key} must be a finite number > 0, got {value}")
        if not 0.0 <= self.thrust_min < self.thrust_max <= 1.0:
            raise ConfigError(
                f"drone.thrust_min and drone.thrust_max must satisfy 0 <= thrust_min < thrust_max <= 1, "
                f"got {self.thrust_min}, {self.thrust_max}"
            )
        omega = list(self.omega_max)
        if len(omega) != 3 or not all(math.isfinite(w) and w > 0 for w in omega):
            raise ConfigError(f"drone.omega_max must be 3 finite rates > 0 (rad/s), got {omega}")
        for key in ("physics_hz", "control_hz"):
            value = getattr(self, key)
            if int(value) != value or value <= 0:
                raise ConfigError(f"drone.{key} must be a positive integer (Hz), got {value}")
        if self.physics_hz % self.control_hz != 0:
            raise ConfigError(
                f"drone.physics_hz must be an integer multiple of drone.control_hz, "
                f"got {self.physics_hz} and {self.control_hz}"
            )
        if not self.thrust_min <= self.hover_thrust <= self.thrust_max:
            raise ConfigError(
                f"drone.k_th={self.k_th} N cannot hover drone.mass={self.mass} kg: hover needs normalised "
                f"thrust {self.hover_thrust:.3f}, outside [{self.thrust_min}, {self.thrust_max}]; raise k_th"
            )

    @property
    def dt(self) -> float:
        """Control period in s (zero-order hold of u)."""
        return 1.0 / self.control_hz

    @property
    def substeps(self) -> int:
        """RK4 substeps per control period."""
        return int(self.physics_hz // self.control_hz)

    @property
    def hover_thrust(self) -> float:
        """Normalised thrust that balances gravity: m g / k_th."""
        return self.mass * self.gravity / self.k_th

    @property
    def u_min(self) -> Array:
        """[4] lower input bounds [thrust_min, -omega_max]."""
        return np.array([self.thrust_min, *(-float(w) for w in self.omega_max)])

    @property
    def u_max(self) -> Array:
        """[4] upper input bounds [thrust_max, omega_max]."""
        return np.array([self.thrust_max, *(float(w) for w in self.omega_max)])

    @property
    def theta(self) -> Array:
        """[2] nominal model parameters [mass kg, k_th N]."""
        return np.array([self.mass, self.k_th], dtype=np.float64)


