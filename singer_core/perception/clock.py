"""The on-board perception clock: perception runs at its own rate (12 Hz on the reference hardware)
beside the 20 Hz control loop, phase-locked to the start of the flight.

Shared by the policy runtime (which image is the latest) and the closed-loop evaluation (which steps
need a render at all), so both agree on exactly which control steps get a new frame.
"""

from __future__ import annotations

import numpy as np

EPS_T = 1e-6  # s: tolerance on "perception is due", so 0.25 s >= 3/12 s despite rounding


def perception_due(t: float | np.ndarray, next_t: np.ndarray) -> np.ndarray:
    """[B] bool: an update is due at time t given the next due times next_t [B] (-inf: now)."""
    next_t = np.asarray(next_t, np.float64)
    return np.broadcast_to(np.asarray(t, np.float64), next_t.shape) >= next_t - EPS_T


def advance(t: float | np.ndarray, next_t: np.ndarray, due: np.ndarray, period: float) -> np.ndarray:
    """Next due times after updating the `due` flights at time t: the first slot after t on the grid
    started by the first update (slots missed in between are dropped, not caught up)."""
    next_t = np.asarray(next_t, np.float64)
    t = np.broadcast_to(np.asarray(t, np.float64), next_t.shape)
    base = np.where(np.isfinite(next_t), next_t, t)
    skip = np.floor((t - base) / period + EPS_T) + 1
    return np.where(due, base + skip * period, next_t)
