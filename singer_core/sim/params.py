"""The simulator's parameters: `SimParams` (config group `sim`), `RandomizationParams` (`randomization`) and
`RolloutParams`, apart from the simulator so that composing the config imports no torch or CasADi."""

from __future__ import annotations

from dataclasses import dataclass

from singer_core.errors import ConfigError


@dataclass(frozen=True)
class SimParams:
    """collision_min_opacity: Gaussians at least this opaque are solid (collision checks).
    goal_radius: metres from the target centroid that count as "reached" (the paper's goal region).
    near_radius: metres for "sub-metre proximity"."""

    collision_min_opacity: float
    goal_radius: float
    near_radius: float

    def __post_init__(self) -> None:
        if not 0.0 <= self.collision_min_opacity <= 1.0:
            raise ConfigError(f"sim.collision_min_opacity must be in [0, 1], got {self.collision_min_opacity}")
        if self.goal_radius <= 0 or self.near_radius <= 0:
            raise ConfigError(f"sim.goal_radius and sim.near_radius must be > 0, got {self.goal_radius}, {self.near_radius}")




@dataclass(frozen=True)
class RandomizationParams:
    """Domain randomisation of one rollout (SINGER/SOUS-VIDE style).

    mass_scale, k_th_scale: [lo, hi] multipliers of the nominal airframe (uniform)
    position_noise: m, uniform ± per axis on the start position
    velocity_noise: m/s, uniform ± per axis on the start velocity
    attitude_noise_deg: rotation of the start attitude about a random axis, uniform in [0, this]
    time_jitter: s, uniform ± on each evenly spread start time along the branch
    rollouts_per_branch: repetitions (start times) per branch
    goal_hold_s: s of hovering at the goal appended to each branch when the start times are spread, so
        the last windows show the expert braking and holding at the object (the reference past its end
        repeats the hover at the goal); without them a policy never sees how to stop
    thrust_noise, rate_noise: std of Gaussian noise added to the expert's normalized thrust and body
        rates (rad/s) before they are applied, held for one control step. The dataset keeps the clean
        expert command as the label (DART, Laskey et al. 2017): the drone drifts off the reference the
        way a learned policy would, and the labels show how the expert recovers.
    """

    mass_scale: list[float]
    k_th_scale: list[float]
    position_noise: float
    velocity_noise: float
    attitude_noise_deg: float
    time_jitter: float
    rollouts_per_branch: int
    goal_hold_s: float = 0.0
    thrust_noise: float = 0.0
    rate_noise: float = 0.0

    def __post_init__(self) -> None:
        for key in ("mass_scale", "k_th_scale"):
            lo_hi = list(getattr(self, key))
            if len(lo_hi) != 2 or not 0 < lo_hi[0] <= lo_hi[1]:
                raise ConfigError(f"randomization.{key} must be [lo, hi] with 0 < lo <= hi, got {lo_hi}")
        for key in ("position_noise", "velocity_noise", "attitude_noise_deg", "time_jitter", "goal_hold_s", "thrust_noise",
                    "rate_noise"):
            if getattr(self, key) < 0:
                raise ConfigError(f"randomization.{key} must be >= 0, got {getattr(self, key)}")
        if self.attitude_noise_deg >= 90:
            raise ConfigError(f"randomization.attitude_noise_deg must be < 90, got {self.attitude_noise_deg}")
        if self.rollouts_per_branch < 1:
            raise ConfigError(f"randomization.rollouts_per_branch must be >= 1, got {self.rollouts_per_branch}")


@dataclass(frozen=True)
class RolloutParams:
    """window_steps: samples per rollout (2 s at 20 Hz = 40); max_tracking_error: m from the
    reference beyond which a rollout counts as diverged."""

    window_steps: int
    max_tracking_error: float

    def __post_init__(self) -> None:
        if self.window_steps < 2:
            raise ConfigError(f"dataset window must have >= 2 steps, got {self.window_steps}")
        if self.max_tracking_error <= 0:
            raise ConfigError(f"expert.max_tracking_error must be > 0, got {self.max_tracking_error}")


