"""DAgger's configuration (config group `dagger`), apart from the flying code so the config schema loads it
without the simulator: a round k flies the policy of round k-1 (round 1: the behaviour-cloned one) from
`starts` randomised starts per training target, the expert relabels what it visited, and training resumes
from round k-1's weights on the expert data plus every round's windows so far (Ross et al. 2011)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from singer_core.errors import ConfigError


@dataclass(frozen=True)
class DaggerParams:
    """DAgger rounds (conf/dagger/default.yaml).

    rounds: DAgger rounds after behaviour cloning (0: plain behaviour cloning, the plan has no round nodes)
    starts: flights per training target and round whose states become data (the evaluation's start protocol:
        hovering eval.start_distance from the object, facing it, on a seed stream of DAgger's own)
    held_out: flights per training target and round flown by the policy alone (β = 0) from other starts of
        that stream, never data: the round's closed-loop goal rate on training targets
    beta: β per round, round k takes beta[k-1] (the last entry repeats): the share of control steps where the
        expert's command is applied instead of the policy's (1: expert flights, 0: the policy's own states)
    batch_size: flights flown in lockstep (one batched render per step)
    epochs_history / epochs_command: epochs of each training stage per round, warm-started from round k-1
    The windows are the dataset's (dataset.window_s): the shards take one window length.
    """

    rounds: int = 0
    starts: int = 24
    held_out: int = 4
    beta: list[float] = field(default_factory=lambda: [0.0])
    batch_size: int = 8
    epochs_history: int = 0
    epochs_command: int = 10

    def __post_init__(self) -> None:
        for key in ("rounds", "held_out", "epochs_history", "epochs_command"):
            if getattr(self, key) < 0:
                raise ConfigError(f"dagger.{key} must be >= 0, got {getattr(self, key)}")
        for key in ("starts", "batch_size"):
            if getattr(self, key) < 1:
                raise ConfigError(f"dagger.{key} must be >= 1, got {getattr(self, key)}")
        if not self.beta or not all(math.isfinite(b) and 0.0 <= b <= 1.0 for b in self.beta):
            raise ConfigError(f"dagger.beta must be a non-empty list of numbers in [0, 1], got {list(self.beta)}")

    def beta_of(self, k: int) -> float:
        """β of round k (1-based): beta[k-1], the last entry for later rounds."""
        if k < 1:
            raise ConfigError(f"DAgger rounds count from 1, got round {k}")
        return float(self.beta[min(k, len(self.beta)) - 1])
