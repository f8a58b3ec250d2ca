"""Control: the privileged CasADi MPC expert that flies shaped trajectories under randomised dynamics, the tree
expert that flies it along the RRT* tree from any state (evaluation's `expert`, DAgger's labels), the baseline."""

from __future__ import annotations

from singer_core.lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "params": ("BaselineParams", "MPCParams", "TreeExpertParams"),
    "baseline": ("BaselineController", "BaselineState", "target_mask"),
    "mpc": ("MPCError", "MPCExpert", "MPCState", "SolveInfo", "TrackResult", "track"),
    "tree_expert": ("ExpertMap", "RelabelResult", "TreeExpert", "TreeExpertError", "TreeExpertState"),
})
