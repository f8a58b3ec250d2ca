"""The evaluation protocol's parameters (config group `eval`): `EvalParams` and its splits, apart from the
closed loop so that composing the config imports no torch."""

from __future__ import annotations

from dataclasses import dataclass, field

from singer_core.errors import ConfigError

# The evaluation ladder, on the same trials: the privileged tree expert (the ceiling of imitation), the command head fed
# the true body-frame goal instead of vision (control learning without perception), the vision policy, the baseline.
CONTROLLERS = ("expert", "policy_state", "policy", "baseline")


@dataclass(frozen=True)
class EvalTarget:
    """scene: a conf/scene name; query: the language query."""

    scene: str
    query: str


@dataclass(frozen=True)
class EvalSplit:
    """name: easy | medium | hard (any label); targets: the (scene, query) pairs flown in this split."""

    name: str
    targets: list[EvalTarget]

    def __post_init__(self) -> None:
        if not self.targets:
            raise ConfigError(f"eval.splits['{self.name}'].targets is empty; list at least one {{scene, query}}")


@dataclass(frozen=True)
class EvalParams:
    """Closed-loop evaluation protocol (config group `eval`).

    splits: named lists of targets; trials_per_split: trials per split and controller, spread evenly
    over the split's targets; batch_size: trials flown in lockstep (one batched render per step);
    duration_s: max flight time; start_distance: [lo, hi] m from the centroid (lo > sim.goal_radius);
    yaw_jitter_deg: heading offset from "facing the centroid", uniform ±, kept only if the centroid
    stays in view; altitude: [lo, hi] m above the floor the start height is clamped to (the planner's
    rule); altitude_jitter: m, uniform ± on the start height; start_clearance: m from solid Gaussians;
    still_speed (m/s), still_rate (rad/s), still_time_s: a trial ends after hovering this long;
    seed: root seed of starts and θ; video_trials: trials per split and controller whose frames are
    kept for the MP4; controllers: the rungs of CONTROLLERS flown on the same trials
    """

    splits: list[EvalSplit]
    trials_per_split: int = 20
    batch_size: int = 8
    duration_s: float = 15.0
    start_distance: list[float] = field(default_factory=lambda: [3.0, 6.0])
    yaw_jitter_deg: float = 15.0
    altitude: list[float] = field(default_factory=lambda: [1.0, 2.0])
    altitude_jitter: float = 0.2
    start_clearance: float = 0.6
    still_speed: float = 0.1
    still_rate: float = 0.1
    still_time_s: float = 2.0
    seed: int = 0
    video_trials: int = 2
    controllers: list[str] = field(default_factory=lambda: ["expert", "policy_state", "policy", "baseline"])

    def __post_init__(self) -> None:
        bad = [c for c in self.controllers if c not in CONTROLLERS]
        if bad or not self.controllers or len(set(self.controllers)) != len(self.controllers):
            raise ConfigError(f"eval.controllers must be distinct names from {list(CONTROLLERS)}, got {list(self.controllers)}")
        if not self.splits:
            raise ConfigError("eval.splits is empty; define at least one split with targets")
        names = [s.name for s in self.splits]
        if len(set(names)) != len(names):
            raise ConfigError(f"eval.splits names must be unique, got {names}")
        for key in ("trials_per_split", "batch_size"):
            if getattr(self, key) < 1:
                raise ConfigError(f"eval.{key} must be >= 1, got {getattr(self, key)}")
        for key in ("duration_s", "start_clearance", "still_speed", "still_rate", "still_time_s"):
            if not getattr(self, key) > 0:
                raise ConfigError(f"eval.{key} must be > 0, got {getattr(self, key)}")
        lo_hi = list(self.start_distance)
        if len(lo_hi) != 2 or not 0 < lo_hi[0] <= lo_hi[1]:
            raise ConfigError(f"eval.start_distance must be [lo, hi] metres with 0 < lo <= hi, got {lo_hi}")
        alt = list(self.altitude)
        if len(alt) != 2 or not 0 <= alt[0] <= alt[1]:
            raise ConfigError(f"eval.altitude must be [lo, hi] metres above the floor with 0 <= lo <= hi, got {alt}")
        if not 0 <= self.yaw_jitter_deg < 90:
            raise ConfigError(f"eval.yaw_jitter_deg must be in [0, 90), got {self.yaw_jitter_deg}")
        if self.altitude_jitter < 0 or self.video_trials < 0:
            raise ConfigError(f"eval.altitude_jitter and eval.video_trials must be >= 0, got "
                              f"{self.altitude_jitter}, {self.video_trials}")


