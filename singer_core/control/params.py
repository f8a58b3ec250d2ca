"""The controllers' parameters: `MPCParams` (config group `expert`), `TreeExpertParams` (`tree_expert`) and
`BaselineParams` (`baseline`), apart from the controllers so that composing the config imports no CasADi or torch."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from singer_core.errors import ConfigError

if TYPE_CHECKING:
    from singer_core.dynamics.params import DroneParams

SOLVERS = ("sqp_hpipm", "ipopt")
QP_MODES = ("speed_abs", "speed", "balance", "robust")


@dataclass(frozen=True)
class MPCParams:
    """Tracking MPC (config group `expert`, option `mpc`).

    horizon_s: s, prediction horizon; horizon_s x drone.control_hz steps of drone.dt
    model_substeps: RK4 substeps per control period inside the prediction model
    w_position, w_velocity: [3] weights on world-frame errors (per m², per (m/s)²)
    w_attitude: [3] weights on the vector part of q_ref^-1 (x) q (≈ half-angle errors)
    w_input: [4] weights on u - u_ref (normalised thrust, body rates); must be > 0
    terminal_factor: multiplier of the state weights at the last stage
    solver: sqp_hpipm (fast path) | ipopt (reference)
    sqp_iter: Gauss-Newton iterations per warm-started solve (1 = real-time iteration)
    sqp_cold_iter: iterations for a solve without a warm start (the first one, or after a reset)
    sqp_step_tol: stop iterating once the step's infinity norm falls below this
    sqp_require_convergence: count a solve whose last step is above sqp_step_tol as failed
    qp_mode: HPIPM mode: speed_abs | speed | balance | robust; qp_max_iter: HPIPM iteration cap
    ipopt_max_iter, ipopt_tol, ipopt_mu_init: IPOPT iteration cap, tolerance, initial barrier
    codegen: compile the QP-data function to C and load it where `compiler` is found on PATH (the solves are
        bit-identical to CasADi's virtual machine, ~2.4x faster); without the compiler the virtual machine runs,
        with one warning. false: always the virtual machine
    codegen_flags: compiler flags, e.g. ["-O1"]; compiler: compiler executable
    cache_dir: directory for compiled libraries (keyed by a source hash); empty = the temp dir
    max_tracking_error: m; a rollout that strays farther than this from its reference is
        discarded as diverged (never written to the dataset)
    """

    horizon_s: float
    model_substeps: int
    w_position: list[float]
    w_velocity: list[float]
    w_attitude: list[float]
    w_input: list[float]
    terminal_factor: float
    solver: str
    sqp_iter: int
    sqp_cold_iter: int
    sqp_step_tol: float
    sqp_require_convergence: bool
    qp_mode: str
    qp_max_iter: int
    ipopt_max_iter: int
    ipopt_tol: float
    ipopt_mu_init: float
    codegen: bool
    codegen_flags: list[str]
    compiler: str
    cache_dir: str
    max_tracking_error: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.horizon_s) and self.horizon_s > 0):
            raise ConfigError(f"expert.horizon_s must be a finite number > 0 (s), got {self.horizon_s}")
        for key, n, strict in (
            ("w_position", 3, False),
            ("w_velocity", 3, False),
            ("w_attitude", 3, False),
            ("w_input", 4, True),
        ):
            w = list(getattr(self, key))
            if len(w) != n or not all(math.isfinite(v) and (v > 0 if strict else v >= 0) for v in w):
                raise ConfigError(f"expert.{key} must be {n} finite weights {'> 0' if strict else '>= 0'}, got {w}")
        if not (math.isfinite(self.terminal_factor) and self.terminal_factor > 0):
            raise ConfigError(f"expert.terminal_factor must be > 0, got {self.terminal_factor}")
        if self.solver not in SOLVERS:
            raise ConfigError(f"expert.solver must be one of {list(SOLVERS)}, got '{self.solver}'")
        if self.qp_mode not in QP_MODES:
            raise ConfigError(f"expert.qp_mode must be one of {list(QP_MODES)}, got '{self.qp_mode}'")
        for key in ("model_substeps",):
            if getattr(self, key) < 1:
                raise ConfigError(f"expert.{key} must be >= 1, got {getattr(self, key)}")
        for key in ("sqp_iter", "sqp_cold_iter", "qp_max_iter", "ipopt_max_iter"):
            if getattr(self, key) < 0:
                raise ConfigError(f"expert.{key} must be >= 0, got {getattr(self, key)}")
        for key in ("sqp_step_tol", "ipopt_tol", "ipopt_mu_init"):
            if not (math.isfinite(getattr(self, key)) and getattr(self, key) > 0):
                raise ConfigError(f"expert.{key} must be a finite number > 0, got {getattr(self, key)}")
        if not (math.isfinite(self.max_tracking_error) and self.max_tracking_error > 0):
            raise ConfigError(f"expert.max_tracking_error must be > 0 (m), got {self.max_tracking_error}")
        if self.codegen and not self.compiler:
            raise ConfigError("expert.compiler must name a C compiler when expert.codegen is true (e.g. gcc)")

    def horizon_steps(self, drone: DroneParams) -> int:
        """N = horizon_s x control_hz, which must be a whole number of control periods."""
        n = self.horizon_s * drone.control_hz
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ConfigError(
                f"expert.horizon_s={self.horizon_s} s is not a whole number of control periods at "
                f"drone.control_hz={drone.control_hz}; use a multiple of {drone.dt} s"
            )
        return int(round(n))


@dataclass(frozen=True)
class TreeExpertParams:
    """How the expert finds its way along the tree (config conf/expert/tree_expert.yaml).

    candidates: nearest tree nodes considered from the drone's position
    link_clearance: m, a candidate counts as reachable if the straight segment drone->node keeps this
        far from every solid Gaussian (drone radius plus a margin)
    link_check: m, sample spacing along that segment
    waypoint_tolerance: m, consecutive waypoints of the drone-prefixed branch closer than this are merged
    hold_radius: m, within this of the root the reference is a hover at the root
    replan_period_s: s, closed loop re-plans at least this often (0: only on tracking error)
    replan_error: m, closed loop re-plans when the drone is farther than this from its reference
    lead_time_s: s; the lead point p + v lead_time_s: where a moving drone will be this much later flying
        straight on (used when that segment is free and at least waypoint_tolerance long)
    lead_speed_ratio: when the reference joining the tree straight from the drone would start slower than
        this fraction of the drone's speed (a turn too tight for that speed), the one through the lead point
        and the node nearest it is tried, and the faster start kept (0: never)
    """

    candidates: int = 8
    link_clearance: float = 0.3
    link_check: float = 0.1
    waypoint_tolerance: float = 0.25
    hold_radius: float = 0.2
    replan_period_s: float = 1.0
    replan_error: float = 0.5
    lead_time_s: float = 0.4
    lead_speed_ratio: float = 0.8

    def __post_init__(self) -> None:
        if self.candidates < 1:
            raise ConfigError(f"tree_expert.candidates must be >= 1, got {self.candidates}")
        for key in ("link_clearance", "waypoint_tolerance", "hold_radius", "replan_period_s", "lead_time_s",
                    "lead_speed_ratio"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"tree_expert.{key} must be a finite number >= 0, got {v}")
        for key in ("link_check", "replan_error"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"tree_expert.{key} must be a finite number > 0, got {v}")


@dataclass(frozen=True)
class BaselineParams:
    """Gains and thresholds of the semantic-servoing baseline (config group `baseline`).

    mask_threshold: normalised score (running max = 1) a pixel needs to belong to the target
    min_mask_pixels: a mask smaller than this counts as "target not seen"
    stop_fraction: hover (latched) once the target mask covers this fraction of the image
    forward_speed: m/s flown towards a centred target
    align_deg: the forward speed fades linearly to 0 as |bearing| grows to this (deg)
    yaw_kp: 1/s, yaw rate per rad of bearing; yaw_kd: s, yaw rate per rad/s of bearing change
    yaw_rate_max: rad/s, bound on the commanded yaw rate (also bounded by drone.omega_max)
    search_yaw_rate: rad/s, turn rate towards the last bearing while no target is seen
    velocity_kp: 1/s, forward acceleration per m/s of speed error; lateral_kp: the same sideways
    max_tilt_deg: bound on the commanded roll and pitch
    attitude_kp: 1/s, roll/pitch rate per rad of attitude error
    altitude_kp: 1/s², altitude_kd: 1/s, altitude_ki: 1/s³ gains of the altitude PID (m/s² per m)
    altitude_i_max: m s, bound on the altitude error integral (anti-windup)
    thrust_tau_s: s, time constant of the k_th/m (hover thrust) estimate; 0 disables it (nominal k_th/m)
    """

    mask_threshold: float = 0.8
    min_mask_pixels: int = 1
    stop_fraction: float = 0.06
    forward_speed: float = 1.0
    align_deg: float = 30.0
    yaw_kp: float = 2.0
    yaw_kd: float = 0.1
    yaw_rate_max: float = 1.5
    search_yaw_rate: float = 0.6
    velocity_kp: float = 1.5
    lateral_kp: float = 1.5
    max_tilt_deg: float = 15.0
    attitude_kp: float = 8.0
    altitude_kp: float = 4.0
    altitude_kd: float = 3.0
    altitude_ki: float = 1.0
    altitude_i_max: float = 2.0
    thrust_tau_s: float = 0.1

    def __post_init__(self) -> None:
        if not 0.0 < self.mask_threshold < 1.0:
            raise ConfigError(f"baseline.mask_threshold must be in (0, 1), got {self.mask_threshold}")
        if self.min_mask_pixels < 1:
            raise ConfigError(f"baseline.min_mask_pixels must be >= 1, got {self.min_mask_pixels}")
        if not 0.0 < self.stop_fraction <= 1.0:
            raise ConfigError(f"baseline.stop_fraction must be in (0, 1], got {self.stop_fraction}")
        if not 0.0 < self.align_deg <= 90.0:
            raise ConfigError(f"baseline.align_deg must be in (0, 90], got {self.align_deg}")
        if not 0.0 < self.max_tilt_deg < 60.0:
            raise ConfigError(f"baseline.max_tilt_deg must be in (0, 60), got {self.max_tilt_deg}")
        for key in ("forward_speed", "yaw_kp", "yaw_kd", "search_yaw_rate", "velocity_kp", "lateral_kp",
                    "altitude_kd", "altitude_ki", "thrust_tau_s"):
            if not (math.isfinite(getattr(self, key)) and getattr(self, key) >= 0.0):
                raise ConfigError(f"baseline.{key} must be a finite number >= 0, got {getattr(self, key)}")
        for key in ("yaw_rate_max", "attitude_kp", "altitude_kp", "altitude_i_max"):
            if not (math.isfinite(getattr(self, key)) and getattr(self, key) > 0.0):
                raise ConfigError(f"baseline.{key} must be a finite number > 0, got {getattr(self, key)}")


