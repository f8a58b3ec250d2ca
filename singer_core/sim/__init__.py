"""Simulator loop: dynamics + render + collision + metrics."""

from __future__ import annotations

from singer_core.lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "params": ("SimParams",),
    "simulator": ("SimState", "Simulator", "StepInfo"),
    "views": ("find_viewpoint", "look_at_pose", "without_object"),
})
