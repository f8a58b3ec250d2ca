"""Closed-loop metrics: outcome rates with Wilson 95 % intervals, per split and per controller.

Evaluations run tens of trials per split, where the normal-approximation ("Wald") interval is too
narrow and collapses to zero width at 0/n and n/n. The Wilson score interval (Wilson 1927) inverts
the score test instead and stays inside [0, 1]:

    p = k / n,  d = 1 + z² / n
    centre    = (p + z² / (2 n)) / d
    halfwidth = (z / d) * sqrt(p (1 - p) / n + z² / (4 n²))
    interval  = [centre - halfwidth, centre + halfwidth]

with z = 1.959964 (the 97.5 % normal quantile) for 95 %.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from singer_core.errors import SingerError

if TYPE_CHECKING:  # metrics need only the trial records, not the simulator stack
    from singer_core.evaluation.closed_loop import TrialResult

Z95 = 1.959963984540054  # scipy.stats.norm.ppf(0.975)

# Flags every trial carries (not mutually exclusive), reported next to the outcome partition.
FLAGS = ("reached_goal", "sub_metre", "stopped_short", "collision", "out_of_bounds", "not_in_view", "ended_in_goal")


class MetricsError(SingerError):
    """Counts or trial records handed to the metrics are inconsistent."""


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k / n (see the module docstring).

    k successes out of n >= 1 trials; z: normal quantile (1.96 for 95 %). Returns (lo, hi) in [0, 1],
    with lo = 0 exactly at k = 0 and hi = 1 exactly at k = n.
    """
    if int(k) != k or int(n) != n:
        raise MetricsError(f"wilson_interval needs integer counts, got k={k}, n={n}")
    k, n = int(k), int(n)
    if n < 1:
        raise MetricsError(f"wilson_interval needs n >= 1 trials, got n={n}; an empty split has no rate")
    if not 0 <= k <= n:
        raise MetricsError(f"wilson_interval needs 0 <= k <= n, got k={k}, n={n}")
    if not (math.isfinite(z) and z > 0):
        raise MetricsError(f"wilson_interval needs a normal quantile z > 0, got {z}")
    p = k / n
    z2 = z * z
    d = 1.0 + z2 / n
    centre = (p + z2 / (2.0 * n)) / d
    half = (z / d) * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n))
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return lo, hi


@dataclass(frozen=True)
class Rate:
    """k of n trials, with its Wilson 95 % interval [lo, hi]."""

    k: int
    n: int
    lo: float
    hi: float

    @property
    def rate(self) -> float:
        return self.k / self.n

    @classmethod
    def of(cls, flags: Iterable[bool]) -> Rate:
        flags = [bool(f) for f in flags]
        k, n = sum(flags), len(flags)
        lo, hi = wilson_interval(k, n)
        return cls(k, n, lo, hi)

    def to_json(self) -> dict:
        return {"k": self.k, "n": self.n, "rate": self.rate, "ci95": [self.lo, self.hi]}

    def fmt(self) -> str:
        """'45% [31, 60]' (percent, Wilson 95 %)."""
        return f"{100 * self.rate:.0f}% [{100 * self.lo:.0f}, {100 * self.hi:.0f}]"


def _median(values: Sequence[float]) -> float | None:
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return float(np.median(vals)) if vals else None


def summarize_group(trials: Sequence[TrialResult]) -> dict:
    """Metrics of one (split, controller) group as a JSON-able dict.

    outcomes: the partition (see closed_loop.OUTCOMES), each a Rate; flags: the FLAGS rates;
    time_to_goal_median_s over the trials that reached the goal region (None if none did);
    final_distance_median_m over all trials; stopping: time_in_goal_median_s (s inside the goal region)
    over the trials that reached it, final_speed_median_mps over all trials.
    """
    from singer_core.evaluation.closed_loop import OUTCOMES

    if not trials:
        raise MetricsError("summarize_group got no trials; evaluate at least one trial per split and controller")
    unknown = {t.outcome for t in trials} - set(OUTCOMES)
    if unknown:
        raise MetricsError(f"trial outcomes {sorted(unknown)} are not among {list(OUTCOMES)}")
    return {
        "n": len(trials),
        "outcomes": {o: Rate.of(t.outcome == o for t in trials).to_json() for o in OUTCOMES},
        "flags": {f: Rate.of(getattr(t, f) for t in trials).to_json() for f in FLAGS},
        "time_to_goal_median_s": _median([t.time_to_goal for t in trials if t.time_to_goal is not None]),
        "time_to_goal_n": sum(t.time_to_goal is not None for t in trials),
        "final_distance_median_m": _median([t.final_distance for t in trials]),
        "time_in_goal_median_s": _median([t.time_in_goal for t in trials if t.reached_goal]),
        "final_speed_median_mps": _median([t.final_speed for t in trials]),
    }


def summarize(trials: Sequence[TrialResult]) -> dict:
    """{split: {controller: summarize_group(...)}} in the order splits and controllers first appear."""
    if not trials:
        raise MetricsError("summarize got no trials; run the evaluation first")
    groups: dict[str, dict[str, list[TrialResult]]] = {}
    for t in trials:
        groups.setdefault(t.split, {}).setdefault(t.controller, []).append(t)
    return {s: {c: summarize_group(ts) for c, ts in by_ctrl.items()} for s, by_ctrl in groups.items()}


def rate_from_json(d: dict) -> Rate:
    """Inverse of Rate.to_json (for reports built from a metrics file)."""
    return Rate(int(d["k"]), int(d["n"]), float(d["ci95"][0]), float(d["ci95"][1]))
