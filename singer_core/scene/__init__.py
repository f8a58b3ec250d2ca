"""Scenes: `GaussianScene`, procedural scene specs and builders, object templates (PLY I/O in `ply`)."""

from __future__ import annotations

from singer_core.scene.builders import (
    STRUCTURE_LABELS,
    area_extent,
    build_object,
    build_scene,
    navigable_bounds,
    object_parts,
    parts_bbox,
)
from singer_core.scene.gaussian_scene import GaussianScene, SceneObject
from singer_core.scene.spec import ObjectParams, OpeningParams, PartParams, SceneParams
from singer_core.scene.templates import TEMPLATES, template_parts

__all__ = [
    "STRUCTURE_LABELS",
    "TEMPLATES",
    "GaussianScene",
    "ObjectParams",
    "OpeningParams",
    "PartParams",
    "SceneObject",
    "SceneParams",
    "area_extent",
    "build_object",
    "build_scene",
    "navigable_bounds",
    "object_parts",
    "parts_bbox",
    "template_parts",
]
