"""The state variant's privileged input: the goal (the query's centroid) in the drone's body frame.

The `policy_state` rung of the evaluation ladder feeds SV-Net's command head this in place of the vision
feature, so the policy knows exactly where the object is and only has to learn the control:

    goal_body = R(q)ᵀ (c − p)    [..., 3] m, body FRD (x forward, y right, z down)

with p [..., 3] world m and q [..., 4] xyzw body FRD -> world from the true state, c [..., 3] world m the
located centroid. Training builds it from the dataset's states and the centroid stages' outputs, the
evaluation's controller from the simulator's true state and the task's centroid: this one function for both.
"""

from __future__ import annotations

import numpy as np

from singer_core.errors import SingerError
from singer_core.geometry import quat_conj, quat_rotate

GOAL_DIM = 3
GOAL_COLUMNS = ("goal_x", "goal_y", "goal_z")


class StateInputError(SingerError):
    """States or centroids handed to the body-frame transform have the wrong shape."""


def goal_in_body(state: np.ndarray, target: np.ndarray) -> np.ndarray:
    """state [..., 10] true [p, v, q] world; target [..., 3] (or [3], broadcast) centroid world m
    -> [..., 3] float32 the centroid relative to the drone in its body frame (FRD), m."""
    x = np.asarray(state, dtype=np.float64)
    c = np.asarray(target, dtype=np.float64)
    if x.shape[-1] != 10 or c.shape[-1] != 3:
        raise StateInputError(f"goal_in_body needs state [..., 10] (p, v, q) and target [..., 3], got {x.shape} and "
                              f"{c.shape}")
    return quat_rotate(quat_conj(x[..., 6:10]), c - x[..., 0:3]).astype(np.float32)
