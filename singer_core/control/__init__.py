"""Control: the privileged CasADi MPC expert that flies shaped trajectories under randomised dynamics, the tree
expert that flies it along the RRT* tree from any state (evaluation's `expert`, DAgger's labels), the baseline."""

from __future__ import annotations

from singer_core.control.baseline import BaselineController, BaselineParams, BaselineState, target_mask
from singer_core.control.mpc import MPCError, MPCExpert, MPCParams, MPCState, SolveInfo, TrackResult, track
from singer_core.control.tree_expert import (
    ExpertMap,
    RelabelResult,
    TreeExpert,
    TreeExpertError,
    TreeExpertParams,
    TreeExpertState,
)

__all__ = [
    "BaselineController",
    "BaselineParams",
    "BaselineState",
    "ExpertMap",
    "MPCError",
    "MPCExpert",
    "MPCParams",
    "MPCState",
    "RelabelResult",
    "SolveInfo",
    "TrackResult",
    "TreeExpert",
    "TreeExpertError",
    "TreeExpertParams",
    "TreeExpertState",
    "target_mask",
    "track",
]
