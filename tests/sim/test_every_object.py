"""Every object of every shipped scene works end to end (issue 16): its own name locates it, `singer render`'s
viewpoint search finds a pose that sees it, an RRT* tree grows around it, and evaluation gets starts for it.

Large objects are the hard case: a fountain's or a box's centroid lies inside the object, a hedge ring's in the
open middle of it, and a tree's centroid is metres above flight altitude. Besides conf/scene/*.yaml the test
writes a scene of its own with a big box and a tall thin column. MiniLM without the WordNet lexicon: an exact
label is its own nearest label either way, and the lexicon's extra encodings would triple the run time."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from singer_core.dynamics import DroneParams
from singer_core.errors import SingerError
from singer_core.evaluation import EvalParams, EvalTask, FlightSetup, sample_starts
from singer_core.perception.params import PerceptionParams
from singer_core.planning import RRTStar, RRTStarParams
from singer_core.render.camera import CameraParams
from singer_core.render.params import RenderParams
from singer_core.scene.builders import build_scene
from singer_core.scene.gaussian_scene import GaussianScene
from singer_core.semantics import MiniLMEncoder, SemanticsParams, candidate_labels, label_embeddings, locate
from singer_core.sim import SimParams, find_viewpoint
from singer_core.sim.rollouts import RandomizationParams
from tests.configs import load_group, scene_spec

CONF = Path(__file__).resolve().parents[2] / "conf"
SHIPPED = sorted(f.stem for f in (CONF / "scene").glob("*.yaml"))
SETUP = FlightSetup(
    drone=load_group(DroneParams, "drone/default"), camera=load_group(CameraParams, "camera/policy"),
    render=load_group(RenderParams, "render/torch"), sim=load_group(SimParams, "sim/default"),
    perception=load_group(PerceptionParams, "perception/semantic_field"),
    randomization=load_group(RandomizationParams, "randomization/default"),
)
EVAL = load_group(EvalParams, "eval/default")
PLANNER = dataclasses.replace(load_group(RRTStarParams, "planner/rrt_star"), iterations=60)
RENDER_DISTANCE = (2.0, 4.5)  # flows/render.py's viewpoint distance


def written_scene() -> GaussianScene:
    """A 24 x 24 m yard: a 5 x 3 x 2 m container at the origin and a 0.3 m wide, 8 m tall column (centroid 4 m
    up, twice the highest flight altitude) 7 m away; z is down, the ground at z = 0."""
    g = np.arange(-12, 12, 0.3)
    gx, gy = np.meshgrid(g, g)
    ground = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], 1)
    bx, by, bz = np.meshgrid(np.arange(-2.5, 2.51, 0.2), np.arange(-1.5, 1.51, 0.2), np.arange(-2.0, 0.01, 0.2))
    box = np.stack([bx.ravel(), by.ravel(), bz.ravel()], 1)
    cx, cy, cz = np.meshgrid(np.arange(-0.15, 0.16, 0.15), np.arange(-0.15, 0.16, 0.15), np.arange(-8.0, 0.01, 0.2))
    column = np.stack([cx.ravel() + 7.0, cy.ravel(), cz.ravel()], 1)
    means = np.concatenate([ground, box, column]).astype(np.float32)
    ids = np.repeat([0, 1, 2], [len(ground), len(box), len(column)]).astype(np.int32)
    n = len(means)
    rgb = np.array([[0.4, 0.5, 0.3], [0.2, 0.3, 0.8], [0.8, 0.8, 0.8]])[ids]
    return GaussianScene(
        name="written", means=means, quats=np.tile([0, 0, 0, 1.0], (n, 1)).astype(np.float32),
        log_scales=np.full((n, 3), np.log(0.1), np.float32), opacities=np.full(n, 0.9, np.float32),
        sh=((rgb - 0.5) / 0.28209479177387814).astype(np.float32)[:, None], object_ids=ids,
        objects=GaussianScene.summarise_objects(means, ids, ["ground", "shipping container", "stone column"]),
        bounds_min=np.array([-11.5, -11.5, -9.0]), bounds_max=np.array([11.5, 11.5, -0.3]),
    )


@pytest.fixture(scope="module")
def semantics() -> SemanticsParams:
    return dataclasses.replace(load_group(SemanticsParams, "semantics/minilm"), lexicon="none")


@pytest.fixture(scope="module")
def encoder() -> MiniLMEncoder:
    return MiniLMEncoder()


@pytest.fixture(scope="module", params=[*SHIPPED, "written"])
def scene(request) -> GaussianScene:
    """Each scene once per module: a shipped one through the factory's own loader, or the written one."""
    return written_scene() if request.param == "written" else build_scene(scene_spec(request.param))


def object_in_view(x: np.ndarray, points: np.ndarray) -> bool:
    """Whether the pose x [10] sees any of the object's Gaussians points [K, 3] (ignoring occlusion)."""
    k = len(points)
    return bool(SETUP.camera.in_view(np.repeat(x[None, :3], k, 0), np.repeat(x[None, 6:10], k, 0), points).any())


def distances_ok(x: np.ndarray, centroid: np.ndarray, points: np.ndarray, distance, clearance: float) -> bool:
    """find_viewpoint's promise: distance[0] (horizontal) from the centroid, clearance from the object, and
    within distance[1] (horizontal) of its nearest Gaussian."""
    gap = np.linalg.norm(points - x[:3], axis=1)
    return bool(np.linalg.norm((x[:3] - centroid)[:2]) >= distance[0] and gap.min() >= clearance
                and np.linalg.norm((points - x[:3])[:, :2], axis=1).min() <= distance[1])


def test_every_object_locates_gets_a_viewpoint_a_tree_and_starts(scene, semantics, encoder, one_thread):
    """100 % of the scene's object labels pass all four steps; a failure names the label and the step."""
    emb = label_embeddings(scene, encoder)
    solid = scene.opaque_points(SETUP.sim.collision_min_opacity)
    sim = np.zeros(scene.num_gaussians, np.float32)
    labels = candidate_labels(scene.labels, semantics)
    assert len(labels) >= 2
    failures = []
    for i, label in enumerate(labels):
        rng = np.random.default_rng(i)
        step = "locate"
        try:
            loc = locate(scene, label, encoder, semantics, label_emb=emb)
            assert loc.label == label, f"resolved to '{loc.label}'"
            step = "viewpoint"
            x = find_viewpoint(solid, scene.bounds_min, scene.bounds_max, loc.centroid, 2 * SETUP.drone.radius,
                               RENDER_DISTANCE, rng, object_points=loc.points)
            assert distances_ok(x, loc.centroid, loc.points, RENDER_DISTANCE, 2 * SETUP.drone.radius), "viewpoint"
            assert object_in_view(x, loc.points), "viewpoint does not see the object"
            step = "tree"
            tree = RRTStar(PLANNER).build(solid, scene.bounds_min, scene.bounds_max, loc.centroid, rng)
            assert len(tree.nodes) >= 2
            step = "starts"
            task = EvalTask(scene, label, loc.centroid, sim, loc.points)
            x0, theta = sample_starts(task, SETUP, EVAL, rng, 2)
            assert x0.shape == (2, 10) and theta.shape == (2, 2)
            for s in x0:
                assert np.all(s[:3] >= scene.bounds_min) and np.all(s[:3] <= scene.bounds_max)
                assert distances_ok(s, loc.centroid, loc.points, EVAL.start_distance, EVAL.start_clearance), "start"
                assert object_in_view(s, loc.points), "start does not see the object"
        except Exception as e:  # noqa: BLE001 - every label is tried, the failures are reported together
            failures.append(f"{scene.name} / {label}: {step}: {type(e).__name__}: {str(e)[:160]}")
    assert not failures, f"{len(failures)} of {len(labels)} labels fail:\n" + "\n".join(failures)


def test_a_centroid_inside_its_object_needs_the_object_points():
    """The written container's centroid lies inside it: a sight line to the centroid is always blocked by the
    container itself, while one to its surface, with its own Gaussians no obstacle, is clear."""
    scene = written_scene()
    solid = scene.opaque_points(SETUP.sim.collision_min_opacity)
    points = scene.means[scene.object_ids == 1].astype(np.float64)
    centroid = points.mean(axis=0)
    args = (solid, scene.bounds_min, scene.bounds_max, centroid, 0.4, RENDER_DISTANCE)
    with pytest.raises(SingerError, match="no free viewpoint"):
        find_viewpoint(*args, np.random.default_rng(0), tries=300)
    x = find_viewpoint(*args, np.random.default_rng(0), tries=300, object_points=points)
    assert distances_ok(x, centroid, points, RENDER_DISTANCE, 0.4) and object_in_view(x, points)
