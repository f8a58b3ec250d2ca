"""Randomised expert rollouts: kept windows are clean, bad ones are counted, seeds reproduce."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from singer_core.control import MPCExpert, MPCParams
from singer_core.dynamics import DroneParams
from singer_core.errors import ConfigError
from singer_core.planning import TrajectoryParams, shape_trajectory
from singer_core.render.camera import CameraParams
from singer_core.sim import SimParams, Simulator
from singer_core.sim.rollouts import RandomizationParams, RolloutParams, randomized_rollouts
from tests.configs import load_group as load
from tests.sim.test_simulator import wall_scene

CONF = Path(__file__).resolve().parents[2] / "conf"




@pytest.fixture(scope="module")
def setup():
    drone = load(DroneParams, CONF / "drone" / "default.yaml")
    expert = MPCExpert(dataclasses.replace(load(MPCParams, CONF / "expert" / "mpc.yaml"), horizon_s=1.0), drone)
    scene = wall_scene()
    sim = Simulator(scene, drone, CameraParams(64, 36, 90.0, 0.05, 50.0), SimParams(0.3, 2.0, 1.0))
    tp = load(TrajectoryParams, CONF / "trajectory" / "default.yaml")
    centroid = np.array([2.9, 0.0, -1.5])
    free = shape_trajectory(np.array([[-3.0, -2.0, -1.5], [-1.0, -1.0, -1.5], [0.5, 0.0, -1.5]]), centroid, tp, drone)
    return drone, expert, sim, free, centroid, tp


def test_rollouts_are_clean_windows_and_reproducible(setup):
    drone, expert, sim, free, _, _ = setup
    rp = load(RandomizationParams, CONF / "randomization" / "default.yaml")
    rp = dataclasses.replace(rp, rollouts_per_branch=3)
    args = ([free, free], [0, 1], sim, expert, rp, RolloutParams(40, 1.5))
    a = randomized_rollouts(*args, np.random.SeedSequence(7, spawn_key=(0, 0)))
    b = randomized_rollouts(*args, np.random.SeedSequence(7, spawn_key=(0, 0)))
    c = randomized_rollouts(*args, np.random.SeedSequence(8, spawn_key=(0, 0)))
    assert a.stats["attempted"] == 6 and a.stats["kept"] == 6 and a.stats["mpc_failures"] == 0
    assert a.states.shape == (6, 40, 10) and a.actions.shape == (6, 40, 4) and a.num_samples == 240
    assert np.array_equal(a.states, b.states) and np.array_equal(a.actions, b.actions)
    assert not np.array_equal(a.states, c.states)
    # Randomisation stays in its ranges; actions stay inside the input box; time is the control grid.
    ratio = a.theta / drone.theta
    assert np.all((ratio >= 0.7 - 1e-6) & (ratio <= 1.3 + 1e-6)) and len(np.unique(a.theta[:, 0])) == 6
    assert np.all(a.actions >= drone.u_min - 1e-6) and np.all(a.actions <= drone.u_max + 1e-6)
    np.testing.assert_allclose(a.t, np.arange(40) * drone.dt, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(a.states[..., 6:10], axis=-1), 1.0, atol=1e-5)
    assert len(set(a.rollout_ids.tolist())) == 6
    # Each rollout starts within the perturbation box around the reference at its start time.
    k0 = np.minimum(np.round(a.start_times / drone.dt).astype(int), len(free.t) - 1)  # past the end: the hover
    ref = free.x_ref[k0]
    assert np.all(np.abs(a.states[:, 0, :3] - ref[:, :3]) <= 0.4 + 1e-5)
    assert np.all(np.abs(a.states[:, 0, 3:6] - ref[:, 3:6]) <= 0.4 + 1e-5)
    assert np.all((a.start_times >= 0) & (a.start_times <= free.duration + rp.goal_hold_s - 2.0 + 1e-9))


def test_goal_hold_spreads_windows_into_the_hover_at_the_goal(setup):
    """With goal_hold_s the last windows end past the branch's end, so the data shows the expert stopping."""
    _, expert, sim, free, _, _ = setup
    rp = load(RandomizationParams, CONF / "randomization" / "default.yaml")
    base = dataclasses.replace(rp, rollouts_per_branch=4, time_jitter=0.0, thrust_noise=0.0, rate_noise=0.0)
    runs = {hold: randomized_rollouts([free], [0], sim, expert, dataclasses.replace(base, goal_hold_s=hold),
                                      RolloutParams(40, 1.5), np.random.SeedSequence(5, spawn_key=(0,)))
            for hold in (0.0, 3.0)}
    assert runs[0.0].start_times.max() <= free.duration - 2.0 + 1e-9
    last = runs[3.0].start_times.max()
    assert last > free.duration - 2.0 + 0.5  # the last window ends in the hover
    # ...where the expert holds the goal: nearly at rest, close to the branch's final point.
    i = int(np.argmax(runs[3.0].start_times))
    end = runs[3.0].states[i, -1]
    assert np.linalg.norm(end[3:6]) < 0.3 and np.linalg.norm(end[:3] - free.position[-1]) < 0.5


def test_dart_noise_perturbs_the_flight_but_labels_stay_the_experts(setup):
    """With command noise the drone flies u + noise while the stored label is the MPC's clean u: replaying
    the labels no longer reproduces the states; without noise it does (to float32 precision)."""
    from singer_core.dynamics import step

    drone, expert, sim, free, _, _ = setup
    rp = dataclasses.replace(load(RandomizationParams, CONF / "randomization" / "default.yaml"), rollouts_per_branch=2)
    clean = dataclasses.replace(rp, thrust_noise=0.0, rate_noise=0.0)
    noisy = dataclasses.replace(rp, thrust_noise=0.05, rate_noise=0.5)
    runs = {}
    for name, p in (("clean", clean), ("noisy", noisy)):
        runs[name] = randomized_rollouts([free], [0], sim, expert, p, RolloutParams(40, 1.5),
                                         np.random.SeedSequence(3, spawn_key=(0,)))
        assert runs[name].stats["kept"] == 2
    for name, out in runs.items():
        x, u, th = out.states.astype(np.float64), out.actions.astype(np.float64), out.theta.astype(np.float64)
        replay = np.stack([step(drone, x[:, k], u[:, k], th) for k in range(x.shape[1] - 1)], axis=1)
        gap = np.abs(replay[..., :3] - x[:, 1:, :3]).max()
        assert (gap < 1e-4) if name == "clean" else (gap > 1e-3), (name, gap)
    # Labels stay inside the input box; the noisy flight is a different flight from the same starts.
    assert np.all(runs["noisy"].actions >= drone.u_min - 1e-6) and np.all(runs["noisy"].actions <= drone.u_max + 1e-6)
    np.testing.assert_allclose(runs["noisy"].states[:, 0], runs["clean"].states[:, 0])
    assert not np.allclose(runs["noisy"].states[:, -1], runs["clean"].states[:, -1])


def test_colliding_rollouts_are_discarded_and_counted(setup):
    drone, expert, sim, _, centroid, tp = setup
    into_wall = shape_trajectory(np.array([[0.0, 0.0, -1.5], [2.0, 0.0, -1.5], [3.6, 0.0, -1.5]]), centroid + [1.0, 0, 0],
                                 tp, drone)
    rp = dataclasses.replace(load(RandomizationParams, CONF / "randomization" / "default.yaml"), rollouts_per_branch=2,
                             time_jitter=0.0)
    out = randomized_rollouts([into_wall], [0], sim, expert, rp, RolloutParams(40, 1.5),
                              np.random.SeedSequence(0, spawn_key=(0,)))
    assert out.stats["attempted"] == 2
    assert out.stats["kept"] + out.stats["discarded_collision"] + out.stats["discarded_out_of_bounds"] \
        + out.stats["discarded_diverged"] == 2
    assert out.stats["kept"] < 2 and out.states.shape[0] == out.stats["kept"]


@pytest.mark.parametrize(
    "change, key",
    [({"mass_scale": [1.3, 0.7]}, "mass_scale"), ({"position_noise": -1.0}, "position_noise"),
     ({"rollouts_per_branch": 0}, "rollouts_per_branch"), ({"attitude_noise_deg": 95.0}, "attitude_noise_deg")],
)
def test_bad_randomization_names_the_key(change, key):
    rp = load(RandomizationParams, CONF / "randomization" / "default.yaml")
    with pytest.raises(ConfigError, match=f"randomization.{key}"):
        dataclasses.replace(rp, **change)
