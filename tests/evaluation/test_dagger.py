"""DAgger's core: the β-mixture flies the policy at β = 0 and the expert at β = 1; the expert labels what was visited."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from singer_core.control import ExpertMap
from singer_core.dynamics import step
from singer_core.errors import ConfigError
from singer_core.evaluation import (
    ExpertController,
    MixedController,
    PolicyController,
    dagger_batch,
    fly_trials,
    sample_starts,
    window_starts,
)
from singer_core.policy import PolicyRuntime, SVNet, SVNetParams
from tests.evaluation.test_closed_loop import DRONE, SETUP, params


@pytest.fixture(scope="module")
def net() -> SVNet:
    torch.manual_seed(0)
    return SVNet(SVNetParams(image_height=18, image_width=32, vision_pool=[2, 4], dropout=0.0)).eval()


def flights(ctrl, task, p, seed=4, n=3):
    x0, theta = sample_starts(task, SETUP, p, np.random.default_rng(seed), n)
    return fly_trials(ctrl, task, SETUP, p, x0, theta, name="x")


def test_beta_zero_is_the_policy_and_beta_one_the_expert_bit_for_bit(task, tree, expert, net):
    p = params(duration_s=2.0)
    experts = lambda: ExpertController(expert, {(task.scene.name, task.query): tree}, 0.3)  # noqa: E731
    pairs = [(MixedController(PolicyRuntime(net), experts(), beta=0.0), PolicyController(PolicyRuntime(net))),
             (MixedController(PolicyRuntime(net), None, beta=0.0), PolicyController(PolicyRuntime(net))),
             (MixedController(PolicyRuntime(net), experts(), beta=1.0), experts())]
    for mixed, alone in pairs:  # β = 0 without an expert (a DAgger stage relabelling in a worker builds none)
        for a, b in zip(flights(mixed, task, p), flights(alone, task, p), strict=True):
            np.testing.assert_array_equal(a.states, b.states)
    with pytest.raises(ConfigError, match="beta"):
        MixedController(PolicyRuntime(net), experts(), beta=1.5)
    with pytest.raises(ConfigError, match="no expert"):
        MixedController(PolicyRuntime(net), None, beta=0.5)


def test_a_mixture_flies_between_them(task, tree, expert, net):
    p = params(duration_s=2.0)
    ctrl = ExpertController(expert, {(task.scene.name, task.query): tree}, 0.3)
    runs = {beta: flights(MixedController(PolicyRuntime(net), ctrl, beta=beta, seed=1), task, p) for beta in (0.0, 0.5, 1.0)}
    for i in range(3):
        mid = runs[0.5][i].states
        assert not np.array_equal(mid, runs[0.0][i].states) and not np.array_equal(mid, runs[1.0][i].states)


def test_window_starts_cover_every_state_and_end_at_the_last():
    assert window_starts(30, 40) == [] and window_starts(80, 40) == [0, 40] and window_starts(90, 40) == [0, 10, 50]
    for n in (40, 41, 79, 123):
        starts = window_starts(n, 40)
        covered = np.zeros(n, bool)
        for s in starts:
            covered[s: s + 40] = True
        assert covered.all() and starts[-1] + 40 == n


def test_expert_labels_of_expert_flights_replay_them(task, tree, expert):
    """Labels of the states an expert flight visited are the expert's commands: replayed open loop from a
    window's first state for 0.5 s they retrace the flight to centimetres."""
    p = params(duration_s=6.0)
    trials = flights(ExpertController(expert, {(task.scene.name, task.query): tree}, 0.3), task, p, seed=5, n=2)
    emap = ExpertMap.build(tree, task.scene.opaque_points(SETUP.sim.collision_min_opacity))
    batch = dagger_batch(expert, emap, trials, 20)
    assert batch.stats["mpc_failures"] == 0 and batch.stats["flights_too_short"] == 0
    assert batch.states.shape == (batch.stats["windows"], 20, 10) and batch.actions.shape[-1] == 4
    assert np.all(batch.actions >= DRONE.u_min - 1e-6) and np.all(batch.actions <= DRONE.u_max + 1e-6)
    for tr in trials:  # the last window of each flight ends at the last state that had an action
        mine = np.flatnonzero(batch.branch_ids == tr.trial)
        last = mine[np.argmax(batch.start_times[mine])]
        np.testing.assert_allclose(batch.states[last, -1], tr.states[-2], atol=1e-5)
        np.testing.assert_allclose(batch.theta[mine], np.tile(tr.theta, (len(mine), 1)), rtol=1e-6)
    gaps = []
    for w in range(len(batch.states)):
        x = batch.states[w, 0].astype(np.float64)
        for k in range(10):
            x = step(DRONE, x[None], batch.actions[w, k][None].astype(np.float64), batch.theta[w].astype(np.float64))[0]
        gaps.append(np.linalg.norm(x[:3] - batch.states[w, 10, :3]))
    assert np.median(gaps) < 0.03 and max(gaps) < 0.15


def test_dagger_config_loads_and_bad_values_name_the_key():
    from singer_core.evaluation.dagger_params import DaggerParams
    from tests.configs import load_group

    d = load_group(DaggerParams, "dagger/default")
    assert d.rounds == 0  # plain behaviour cloning unless asked
    sched = DaggerParams(beta=[1.0, 0.5])
    assert [sched.beta_of(k) for k in (1, 2, 3)] == [1.0, 0.5, 0.5]  # the last entry repeats
    for bad, key in [({"rounds": -1}, "dagger.rounds"), ({"starts": 0}, "dagger.starts"),
                     ({"beta": [1.5]}, "dagger.beta"), ({"beta": []}, "dagger.beta"),
                     ({"epochs_command": -2}, "dagger.epochs_command")]:
        with pytest.raises(ConfigError, match=key):
            DaggerParams(**bad)
    with pytest.raises(ConfigError, match="from 1"):
        sched.beta_of(0)
