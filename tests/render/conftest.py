"""Fixtures shared by the CPU renderer's tests."""

from __future__ import annotations

import pytest

from singer_core.render import CameraParams
from singer_core.scene import build_scene
from tests.configs import load_group, scene_spec
from tests.render.test_numba_compositor import random_poses


@pytest.fixture(scope="module")
def office():
    """The shipped office (56k Gaussians), the policy camera and 16 poses inside it."""
    scene = build_scene(scene_spec("office"))
    cam = load_group(CameraParams, "camera/policy")
    return scene, cam, random_poses(cam, 16, scene.bounds_min, scene.bounds_max, seed=0)
