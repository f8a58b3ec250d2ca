"""The planner's parameters: `RRTStarParams` (config group `planner`) with its `BranchParams` section, and
`TrajectoryParams` (group `trajectory`), apart from the planners so that composing the config imports no SciPy."""

from __future__ import annotations

import math
from dataclasses import FrozenInstanceError, dataclass, field, fields

from singer_core.errors import ConfigError

SPREADS = ("leaf", "path")


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ConfigError(msg)


@dataclass
class BranchParams:
    """How branches are cut from a tree (config section planner.branches; used by branches.py).

    Immutable like the other parameter classes, but sealed in __post_init__ instead of with
    dataclass(frozen=True): OmegaConf marks a nested frozen dataclass read-only and then cannot
    merge the YAML section into it.

    num_branches: how many branches to keep (fewer if the tree has fewer usable leaves)
    dedup_tolerance: consecutive waypoints closer than this (m) are merged; the result deviates
        from the tree's polyline by less than this
    min_nodes: branches with fewer waypoints (after merging) are dropped
    min_length: branches shorter than this path length (m) are dropped (too short to fly)
    spread: "path" picks branches farthest apart as whole routes (RMS distance of arc-length
        resampled paths), "leaf" farthest apart by start (leaf) position only
    path_samples: points per branch for the "path" distance
    """

    num_branches: int = 110
    dedup_tolerance: float = 0.25
    min_nodes: int = 2
    min_length: float = 1.0
    spread: str = "path"
    path_samples: int = 16

    def __post_init__(self) -> None:
        k = "planner.branches"
        _check(self.num_branches >= 1, f"{k}.num_branches must be >= 1, got {self.num_branches}")
        _check(self.dedup_tolerance >= 0.0, f"{k}.dedup_tolerance must be >= 0 m, got {self.dedup_tolerance}")
        _check(self.min_nodes >= 2, f"{k}.min_nodes must be >= 2 (a leaf and the root), got {self.min_nodes}")
        _check(self.min_length >= 0.0, f"{k}.min_length must be >= 0 m, got {self.min_length}")
        _check(self.spread in SPREADS, f"{k}.spread must be one of {list(SPREADS)}, got '{self.spread}'")
        _check(self.path_samples >= 2, f"{k}.path_samples must be >= 2, got {self.path_samples}")
        object.__setattr__(self, "_sealed", True)

    def __setattr__(self, name: str, value: object) -> None:
        if getattr(self, "_sealed", False):
            raise FrozenInstanceError(f"cannot assign to field '{name}' of frozen BranchParams")
        object.__setattr__(self, name, value)

    def __hash__(self) -> int:
        return hash(tuple(getattr(self, f.name) for f in fields(self)))


@dataclass(frozen=True)
class RRTStarParams:
    """RRT* parameters (config group `planner`, file conf/planner/rrt_star.yaml).

    iterations: samples drawn (each adds at most one node)
    step: eta, the largest steer distance (m)
    step_min: bounded steering as in the reference: a new node lies at least this far from its
        nearest node, even past the sample (0 = plain steering)
    radius_max: eta_max, cap on the neighbour radius r = min(eta_max, gamma (log n / n)^(1/2)) (m)
    gamma_scale: gamma as a multiple of the RRT* bound 2 (1 + 1/d)^(1/d) (mu_free / zeta_d)^(1/d),
        with mu_free the measured free area (1.1, OMPL's default rewire factor)
    rho: obstacle bubble radius (m): no node or edge comes closer to an obstacle point
    edge_check: edge sampling resolution for collision checks (m)
    band_half_height: only points within this height (m) of the planning plane are obstacles, so
        the floor and ceiling do not block; keep it >= rho so every point is >= rho away in 3D too
    goal_radius: r1, the root's distance from the centroid (m); the goal region
    goal_clearance: r2, the root's clearance from obstacles (m); at least rho is always enforced
    goal_candidates: angles tried on the goal circle
    goal_lookahead: free distance (m) looked for behind a candidate root, away from the object
    object_exclusion: nodes and edges stay this far (m) from the centroid itself (the object may
        be sparse in the point cloud); must be < goal_radius
    free_space_resolution: grid spacing (m) used to measure the free area (for gamma)
    branches: branch extraction, see BranchParams
    """

    iterations: int = 2500
    step: float = 1.0
    step_min: float = 0.75
    radius_max: float = 1.0
    gamma_scale: float = 1.1
    rho: float = 0.45
    edge_check: float = 0.1
    band_half_height: float = 0.5
    goal_radius: float = 1.75
    goal_clearance: float = 0.4
    goal_candidates: int = 72
    goal_lookahead: float = 3.0
    object_exclusion: float = 0.5
    free_space_resolution: float = 0.1
    altitude: list[float] = field(default_factory=lambda: [1.0, 2.0])
    branches: BranchParams = field(default_factory=BranchParams)

    def __post_init__(self) -> None:
        p = "planner"
        _check(self.iterations >= 1, f"{p}.iterations must be >= 1, got {self.iterations}")
        alt = list(self.altitude)
        _check(len(alt) == 2 and 0.0 <= alt[0] <= alt[1], f"{p}.altitude must be [min, max] heights in m, got {alt}")
        positive = ("step", "radius_max", "gamma_scale", "rho", "edge_check", "goal_radius", "goal_lookahead")
        for key in (*positive, "free_space_resolution"):
            val = getattr(self, key)
            _check(math.isfinite(val) and val > 0.0, f"{p}.{key} must be > 0, got {val}")
        for key in ("band_half_height", "goal_clearance", "object_exclusion"):
            val = getattr(self, key)
            _check(math.isfinite(val) and val >= 0.0, f"{p}.{key} must be >= 0, got {val}")
        _check(
            0.0 <= self.step_min <= self.step, f"{p}.step_min must be in [0, step={self.step}] m, got {self.step_min}"
        )
        _check(self.goal_candidates >= 4, f"{p}.goal_candidates must be >= 4, got {self.goal_candidates}")
        _check(
            self.object_exclusion < self.goal_radius,
            f"{p}.object_exclusion ({self.object_exclusion}) must be < goal_radius ({self.goal_radius}) "
            "or the root would be excluded",
        )




@dataclass(frozen=True)
class TrajectoryParams:
    """Time scaling and yaw shaping of a branch (config group `trajectory`).

    v_max: m/s, speed bound along the path
    a_max: m/s², bound on the total acceleration magnitude (tangential and centripetal)
    yaw_blend_start, yaw_blend_end: fractions of arc length in [0, 1]; yaw follows the path tangent
        before the start, looks at the centroid after the end, and blends smoothly in between
    smoothing_s: s, width of the Hann kernel that smooths the speed profile in time (limits jerk)
    arc_step: m, arc-length grid spacing used for curvature and the speed profile
    rate_margin: fraction of drone.omega_max the reference body rates may use (the MPC keeps the rest)
    clearance_margin: m beyond the drone radius a shaped trajectory must keep from solid Gaussians;
        the spline can cut corners the tree's straight edges avoid, so shaped branches are re-checked
    a_stop: m/s², the gentler deceleration of the final stop at the goal: speed is capped at
        sqrt(2 a_stop (remaining arc length)), so the arrival brakes over v_max²/(2 a_stop) metres and the
        approach shows slow flight at the distances it starts from; 0 (the default) brakes at a_max
    """

    v_max: float
    a_max: float
    yaw_blend_start: float
    yaw_blend_end: float
    smoothing_s: float
    arc_step: float
    rate_margin: float
    clearance_margin: float = 0.05
    a_stop: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.clearance_margin) and self.clearance_margin >= 0):
            raise ConfigError(f"trajectory.clearance_margin must be >= 0 (m), got {self.clearance_margin}")
        for key in ("v_max", "a_max", "smoothing_s", "arc_step"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"trajectory.{key} must be a finite number > 0, got {value}")
        if not 0.0 <= self.yaw_blend_start <= self.yaw_blend_end <= 1.0:
            raise ConfigError(
                "trajectory.yaw_blend_start and trajectory.yaw_blend_end must satisfy 0 <= start <= end <= 1, "
                f"got {self.yaw_blend_start}, {self.yaw_blend_end}"
            )
        if not 0.0 < self.rate_margin <= 1.0:
            raise ConfigError(f"trajectory.rate_margin must be in (0, 1], got {self.rate_margin}")
        if not (math.isfinite(self.a_stop) and 0 <= self.a_stop <= self.a_max):
            raise ConfigError(f"trajectory.a_stop must be in [0, a_max={self.a_max}] m/s² (0: a_max), got {self.a_stop}")


