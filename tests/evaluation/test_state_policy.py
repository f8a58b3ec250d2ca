"""The `policy_state` evaluation rung: the state-input policy through the on-board runtime, fed the true body-frame
goal, flown on the same trials without rendering."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from singer_core.evaluation import EvaluationError, StatePolicyController, evaluate, fly_trials, sample_starts
from singer_core.policy import PolicyRuntime, SVNet, SVNetParams
from singer_core.policy.state_input import goal_in_body
from singer_core.policy.svnet import StateSVNet
from tests.evaluation.test_closed_loop import SETUP, Hover, params

CFG = SVNetParams(image_height=18, image_width=32, vision_pool=[2, 4], dropout=0.0)


def state_runtime(seed: int = 0) -> PolicyRuntime:
    torch.manual_seed(seed)
    model = StateSVNet.from_history(SVNet(CFG))
    model.set_normalization({"goal": (torch.zeros(3), torch.full((3,), 3.0)),  # commands near hover: flights last
                             "action": (torch.tensor([0.41, 0.0, 0.0, 0.0]), torch.full((4,), 0.01))})
    return PolicyRuntime(model.eval())


class Recording(PolicyRuntime):
    """The runtime, keeping what each step was given."""

    def __init__(self, inner: PolicyRuntime) -> None:
        super().__init__(inner.policy.model, inner.params)
        self.calls: list[dict] = []

    def step(self, state, onboard_obs, semantic_frame, t, goal=None):
        self.calls.append({"onboard": onboard_obs.copy(), "frame": semantic_frame, "goal": goal.copy()})
        return super().step(state, onboard_obs, semantic_frame, t, goal=goal)


def test_the_rung_feeds_the_true_body_frame_goal_and_renders_nothing(task):
    p = params(duration_s=0.5)
    x0, theta = sample_starts(task, SETUP, p, np.random.default_rng(6), 2)
    rt = Recording(state_runtime())
    ctrl = StatePolicyController(rt)
    assert ctrl.privileged and not ctrl.perceives
    trials = fly_trials(ctrl, task, SETUP, p, x0, theta, name="policy_state")
    assert len(trials) == 2 and len(rt.calls) == 10
    first = rt.calls[0]
    np.testing.assert_allclose(first["goal"], goal_in_body(x0, task.target), atol=1e-6)  # the start's goal
    np.testing.assert_allclose(first["onboard"][:, 0], -x0[:, 2], atol=1e-6)  # altitude, as the vision policy gets it
    assert all(c["frame"] is None for c in rt.calls)
    for k, c in enumerate(rt.calls):  # every step: the goal seen from the state it flew from
        for i, t in enumerate(trials):
            if k < len(t.states) - 1:
                np.testing.assert_allclose(c["goal"][i], goal_in_body(t.states[k], task.target), atol=1e-5)


def test_the_rung_pairs_with_the_others_and_refuses_a_vision_policy(task):
    p = params(trials_per_split=2, batch_size=2, duration_s=0.5)
    trials = evaluate({"policy_state": StatePolicyController(state_runtime()), "hover": Hover()}, {"easy": [task]},
                      SETUP, p)
    mine = [t for t in trials if t.controller == "policy_state"]
    other = [t for t in trials if t.controller == "hover"]
    assert len(mine) == len(other) == 2
    np.testing.assert_array_equal([t.positions[0] for t in mine], [t.positions[0] for t in other])  # same starts
    assert mine[0].video_rgb is not None and mine[0].video_rgb.any()  # the video trial is still rendered
    with pytest.raises(EvaluationError, match="state-input policy"):
        StatePolicyController(PolicyRuntime(SVNet(CFG).eval()))
