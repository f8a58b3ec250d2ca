"""The `expert` evaluation rung: privileged observations, the tree expert's flights, and policy/baseline untouched."""

from __future__ import annotations

import numpy as np
import pytest

from singer_core.control.baseline import BaselineController, BaselineParams
from singer_core.evaluation import (
    OBS_KEYS,
    PRIVILEGED_KEYS,
    EvalTask,
    EvaluationError,
    ExpertController,
    evaluate,
    fly_trials,
    sample_starts,
    summarize,
)
from tests.evaluation.test_closed_loop import CAMERA, DRONE, SETUP, Hover, Spy, params


class PrivilegedSpy(Spy):
    privileged, perceives = True, False

    def reset(self, batch, task):
        self.task = task
        return None


def test_a_privileged_controller_gets_the_true_state_and_the_others_do_not(task):
    p = params(duration_s=0.5)
    x0, theta = sample_starts(task, SETUP, p, np.random.default_rng(2), 3)
    spy, plain = PrivilegedSpy(), Spy()
    fly_trials(spy, task, SETUP, p, x0, theta)
    fly_trials(plain, task, SETUP, p, x0, theta)
    assert spy.task is task and len(spy.seen) == len(plain.seen) == 10
    for priv, obs in zip(spy.seen, plain.seen):
        assert tuple(obs) == OBS_KEYS and tuple(priv) == OBS_KEYS + PRIVILEGED_KEYS
        np.testing.assert_array_equal(priv["theta"], theta)
        np.testing.assert_array_equal(priv["target"], np.tile(task.target, (3, 1)))
        assert priv["active"].all() and priv["semantic"] is None and not priv["image"].any()  # not rendered for it
        np.testing.assert_array_equal(priv["altitude"], obs["altitude"])
    np.testing.assert_array_equal(spy.seen[0]["state"], x0)


def test_the_expert_reaches_the_goal_region_and_stops_there(task, tree, expert):
    ctrl = ExpertController(expert, {(task.scene.name, task.query): tree}, SETUP.sim.collision_min_opacity)
    p = params(trials_per_split=6, batch_size=6, duration_s=12.0)
    trials = evaluate({"expert": ctrl, "hover": Hover()}, {"easy": [task]}, SETUP, p)
    flown = [t for t in trials if t.controller == "expert"]
    hover = [t for t in trials if t.controller == "hover"]
    np.testing.assert_array_equal([t.positions[0] for t in flown], [t.positions[0] for t in hover])  # paired starts
    assert all(t.outcome == "goal" and t.end_reason == "still" for t in flown)
    root = tree.nodes[0]
    for t in flown:  # at rest at the tree's root, the goal point next to the object, and it stayed there
        assert np.linalg.norm(t.positions[-1] - root) < 0.15 and t.final_speed < p.still_speed
        assert t.ended_in_goal and t.time_in_goal >= p.still_time_s
        assert t.time_in_goal <= t.duration - t.time_to_goal + DRONE.dt + 1e-9
    m = summarize(trials)["easy"]
    assert m["expert"]["flags"]["ended_in_goal"]["k"] == 6 and m["hover"]["time_in_goal_median_s"] is None
    assert m["expert"]["final_speed_median_mps"] < p.still_speed
    assert flown[0].video_rgb is not None and flown[0].video_rgb.any()  # the video trial is still rendered


def test_flying_the_expert_beside_them_leaves_the_baseline_bit_identical(task, tree, expert):
    base = BaselineController(BaselineParams(stop_fraction=0.25), DRONE, CAMERA)
    ctrl = ExpertController(expert, {(task.scene.name, task.query): tree}, SETUP.sim.collision_min_opacity)
    p = params(trials_per_split=2, batch_size=2, duration_s=3.0)
    alone = evaluate({"baseline": base}, {"easy": [task]}, SETUP, p)
    both = [t for t in evaluate({"expert": ctrl, "baseline": base}, {"easy": [task]}, SETUP, p) if t.controller == "baseline"]
    for a, b in zip(alone, both, strict=True):
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.video_rgb, b.video_rgb)
        assert a.outcome == b.outcome


def test_a_target_without_a_tree_or_with_another_centroid_is_a_clear_error(task, tree, expert):
    p = params(duration_s=0.2)
    x0, theta = sample_starts(task, SETUP, p, np.random.default_rng(0), 1)
    with pytest.raises(EvaluationError, match="no tree for query 'target box'"):
        fly_trials(ExpertController(expert, {}, 0.3), task, SETUP, p, x0, theta)
    moved = EvalTask(task.scene, task.query, task.target + [0.5, 0.0, 0.0], task.similarity)
    with pytest.raises(EvaluationError, match="same centroid"):
        fly_trials(ExpertController(expert, {(task.scene.name, task.query): tree}, 0.3), moved, SETUP, p, x0, theta)
