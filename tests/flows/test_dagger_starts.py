"""DAgger's starts see a large object as an object (issue 14): the standard preset's park fountain encloses its own
centroid, so a sight line to the centroid always crosses the fountain. The round's target carries the object's own
Gaussians, located as evaluation locates them, and gets its starts; aimed at the centroid alone it got none (the
standard preset stopped with "no free viewpoint")."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from singer_core.dynamics import DroneParams
from singer_core.errors import SingerError
from singer_core.evaluation import EvalParams, EvalTask, FlightSetup, sample_starts
from singer_core.perception.params import PerceptionParams
from singer_core.render.camera import CameraParams
from singer_core.render.params import RenderParams
from singer_core.scene.builders import build_scene
from singer_core.semantics import SemanticsParams, label_embeddings, locate, query_scores
from singer_core.semantics.field import query_embedding
from singer_core.sim import SimParams
from singer_core.sim.rollouts import RandomizationParams
from tasks.dagger import dagger_task
from tasks.scene import text_encoder
from tests.configs import load_group, scene_spec


def test_a_round_gets_starts_at_an_object_that_encloses_its_centroid():
    setup = FlightSetup(
        drone=load_group(DroneParams, "drone/default"), camera=load_group(CameraParams, "camera/policy"),
        render=load_group(RenderParams, "render/torch"), sim=load_group(SimParams, "sim/default"),
        perception=load_group(PerceptionParams, "perception/semantic_field"),
        randomization=load_group(RandomizationParams, "randomization/default"))
    params = load_group(EvalParams, "eval/default")
    semantics = dataclasses.replace(load_group(SemanticsParams, "semantics/minilm"), lexicon="none")
    scene = build_scene(scene_spec("park"))
    enc = text_encoder(semantics)
    emb = label_embeddings(scene, enc)
    loc = locate(scene, "fountain", enc, semantics, label_emb=emb)  # what the centroid stage saves
    scores = query_scores(scene, emb, query_embedding(enc, "fountain", semantics), semantics, label=loc.label)

    with pytest.raises(SingerError, match="no free viewpoint"):  # the round's starts before: the centroid only
        sample_starts(EvalTask(scene, "fountain", loc.centroid, scores), setup, params, np.random.default_rng(0), 4)

    task = dagger_task(scene, "fountain", loc.centroid, scores, semantics)
    np.testing.assert_array_equal(task.target, loc.centroid)  # the goal stays the centroid stage's (the tree's root)
    np.testing.assert_array_equal(task.points, loc.points)
    x0, theta = sample_starts(task, setup, params, np.random.default_rng(0), 4)
    assert x0.shape == (4, 10) and theta.shape == (4, 2)
    dist = np.linalg.norm(x0[:, None, :3] - loc.points[None], axis=2).min(1)  # from the fountain's own Gaussians
    assert (dist > setup.sim.goal_radius).all() and (dist <= params.start_distance[1] + 1e-6).all(), dist
