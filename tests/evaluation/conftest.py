"""Fixtures of the expert and DAgger tests: the open scene's task, its RRT* tree and the tree expert."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from singer_core.control import MPCExpert, MPCParams, TreeExpert, TreeExpertParams
from singer_core.evaluation import EvalTask
from singer_core.planning import RRTStar, RRTStarParams, TrajectoryParams
from tests.configs import load_group as load
from tests.evaluation.test_closed_loop import DRONE, SETUP, open_scene

CONF = Path(__file__).resolve().parents[2] / "conf"




@pytest.fixture(autouse=True)
def _one_thread(one_thread):
    """Every evaluation test on one torch thread (tests/conftest.py's fixture)."""
    yield


@pytest.fixture(scope="module")
def task() -> EvalTask:
    scene, similarity = open_scene()
    return EvalTask(scene, "target box", np.array([0.0, 0.0, -0.5]), similarity)


@pytest.fixture(scope="module")
def tree(task):
    planner = dataclasses.replace(load(RRTStarParams, CONF / "planner" / "rrt_star.yaml"), iterations=600)
    scene = task.scene
    return RRTStar(planner).build(scene.opaque_points(SETUP.sim.collision_min_opacity), scene.bounds_min,
                                  scene.bounds_max, task.target, np.random.default_rng(0))


@pytest.fixture(scope="module")
def expert() -> TreeExpert:
    mpc = MPCExpert(dataclasses.replace(load(MPCParams, CONF / "expert" / "mpc.yaml"), codegen=False), DRONE)
    return TreeExpert(load(TreeExpertParams, CONF / "expert" / "tree_expert.yaml"), mpc,
                      load(TrajectoryParams, CONF / "trajectory" / "default.yaml"))
