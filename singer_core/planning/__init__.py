"""Planning: the time-inverted RRT* expert tree, branch extraction and trajectory shaping."""

from __future__ import annotations

from singer_core.lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "params": ("BranchParams", "RRTStarParams", "TrajectoryParams"),
    "branches": ("all_branches", "extract_branches"),
    "rrt_star": ("PlanningError", "RRTStar", "Tree"),
    "trajectory": ("Trajectory", "TrajectoryError", "shape_trajectory"),
})
