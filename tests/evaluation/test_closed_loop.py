"""Closed-loop evaluation on a tiny open scene: outcomes, on-board observations, baselines, reports."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from singer_core.control.baseline import BaselineController, BaselineParams
from singer_core.dynamics import DroneParams
from singer_core.errors import ConfigError, SingerError
from singer_core.evaluation import (
    OBS_KEYS,
    OUTCOMES,
    EvalParams,
    EvalSplit,
    EvalTarget,
    EvalTask,
    EvaluationError,
    FlightSetup,
    PolicyController,
    evaluate,
    fly_trials,
    markdown_table,
    sample_starts,
    summarize,
    write_report,
)
from singer_core.geometry import quat_from_euler, quat_to_rotmat
from singer_core.perception.params import PerceptionParams
from singer_core.render.camera import CameraParams
from singer_core.render.params import RenderParams
from singer_core.scene.gaussian_scene import GaussianScene
from singer_core.sim import SimParams
from singer_core.sim.rollouts import RandomizationParams
from tests.configs import load_group, scene_spec

DRONE = DroneParams(mass=1.144, k_th=1.144 * 9.81 / 0.41, gravity=9.81, thrust_min=0.0, thrust_max=1.0,
                    omega_max=[5.0, 5.0, 5.0], radius=0.2, physics_hz=100, control_hz=20)
CAMERA = CameraParams(width=32, height=18, hfov_deg=82.4, near=0.05, far=50.0, offset=[0.1, 0.0, 0.0])
SETUP = FlightSetup(
    drone=DRONE, camera=CAMERA, render=RenderParams(), sim=SimParams(0.3, 2.0, 1.0),
    perception=PerceptionParams("semantic_field", "max", 1e-6, 12.0),
    randomization=RandomizationParams([0.8, 1.2], [0.8, 1.2], 0.0, 0.0, 0.0, 0.0, 1),
)
SPLIT = [EvalSplit("easy", [EvalTarget("open", "target box")])]


pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py


def open_scene() -> tuple[GaussianScene, np.ndarray]:
    """A 12 x 12 m floor, a wall at x = 5.5 and a 0.8 m box (the target) at the origin, 0.5 m up."""
    g = np.arange(-6, 6, 0.25)
    fx, fy = np.meshgrid(g, g)
    floor = np.stack([fx.ravel(), fy.ravel(), np.zeros(fx.size)], 1)
    wy, wz = np.meshgrid(np.arange(-6, 6, 0.2), np.arange(-3, 0, 0.2))
    wall = np.stack([np.full(wy.size, 5.5), wy.ravel(), wz.ravel()], 1)
    b = np.arange(-0.4, 0.41, 0.1)
    bx, by, bz = np.meshgrid(b, b, b)
    box = np.stack([bx.ravel(), by.ravel(), bz.ravel() - 0.5], 1)
    means = np.concatenate([floor, wall, box]).astype(np.float32)
    ids = np.concatenate([np.zeros(len(floor)), np.ones(len(wall)), np.full(len(box), 2)]).astype(np.int32)
    n = len(means)
    rgb = np.array([[0.5, 0.5, 0.5], [0.8, 0.8, 0.7], [0.9, 0.2, 0.1]])[ids]
    scene = GaussianScene(
        name="open", means=means, quats=np.tile([0, 0, 0, 1.0], (n, 1)).astype(np.float32),
        log_scales=np.full((n, 3), np.log(0.09), np.float32), opacities=np.full(n, 0.9, np.float32),
        sh=((rgb - 0.5) / 0.28209479177387814).astype(np.float32)[:, None], object_ids=ids,
        objects=GaussianScene.summarise_objects(means, ids, ["floor", "wall", "target box"]),
        bounds_min=np.array([-5.5, -5.5, -2.8]), bounds_max=np.array([5.2, 5.5, -0.3]),
    )
    return scene, (ids == 2).astype(np.float32)


@pytest.fixture(scope="module")
def task() -> EvalTask:
    scene, sim = open_scene()
    return EvalTask(scene, "target box", np.array([0.0, 0.0, -0.5]), sim)


def params(**kw) -> EvalParams:
    base = dict(splits=SPLIT, trials_per_split=4, batch_size=4, duration_s=8.0, start_distance=[3.5, 5.0],
                yaw_jitter_deg=10.0, still_time_s=1.0, seed=3, video_trials=1)
    return EvalParams(**{**base, **kw})


# --- controllers written for the tests -------------------------------------------------------------
class Hover:
    """Holds the nominal hover thrust, level: never goes anywhere."""

    def reset(self, batch):
        return None

    def act(self, state, obs):
        return state, np.tile([DRONE.hover_thrust, 0.0, 0.0, 0.0], (len(obs["t"]), 1))


class Privileged:
    """P control to the target on a dead-reckoned position (knows the start and θ; sees only obs)."""

    def __init__(self, x0: np.ndarray, theta: np.ndarray, target: np.ndarray, stop: float = 1.2) -> None:
        self.x0, self.theta, self.target, self.stop = x0, theta, target, stop

    def reset(self, batch):
        return self.x0[:, :3].copy()

    def act(self, p, obs):
        v, q, g = obs["velocity"], obs["quat"], DRONE.gravity
        p = p.copy()
        p[:, 2] = -obs["altitude"]
        err = self.target - p
        err[:, 2] = 0.0  # hold altitude: aim at the point above the target
        dist = np.linalg.norm(err, axis=1, keepdims=True)
        v_des = 0.8 * err * np.clip(dist - self.stop, 0, None) / np.maximum(dist, 1e-6)
        a = 2.0 * (v_des - v)
        a[:, 2] = 4.0 * (self.x0[:, 2] - p[:, 2]) - 3.0 * v[:, 2]
        f_vec = np.array([0.0, 0.0, g]) - a  # (k_th f / m) z_B must equal g z_W - a
        z_des = f_vec / np.linalg.norm(f_vec, axis=1, keepdims=True)
        r = quat_to_rotmat(q)
        z_b = r[:, :, 2]
        thrust = np.linalg.norm(f_vec, axis=1) * self.theta[:, 0] / self.theta[:, 1] / np.maximum(
            np.sum(z_b * z_des, axis=1), 0.5)
        omega = 6.0 * np.einsum("bji,bj->bi", r, np.cross(z_b, z_des))  # world error axis -> body
        omega[:, 2] = 0.0
        return p + v * DRONE.dt, np.concatenate([thrust[:, None], omega], axis=1)


class Spy(Hover):
    def __init__(self):
        self.seen = []

    def act(self, state, obs):
        self.seen.append({k: (None if v is None else np.array(v, copy=True)) for k, v in obs.items()})
        return super().act(state, obs)


# --- tests -----------------------------------------------------------------------------------------
def test_starts_keep_the_query_in_view_and_randomise_theta(task):
    x0, theta = sample_starts(task, SETUP, params(), np.random.default_rng(0), 6)
    d = np.linalg.norm(x0[:, :3] - task.target, axis=1)
    assert np.all((d >= 3.5) & (d <= 5.0 + 0.6))  # horizontal range plus the altitude offset
    assert CAMERA.in_view(x0[:, :3], x0[:, 6:10], np.tile(task.target, (6, 1))).all()
    np.testing.assert_allclose(-x0[:, 2], 1.0, atol=0.2 + 1e-9)  # box centroid 0.5 m up, clamped to [1, 2]
    assert len({round(v, 6) for v in theta[:, 0]}) == 6
    assert np.all((theta / DRONE.theta >= 0.8) & (theta / DRONE.theta <= 1.2))


def test_privileged_controller_reaches_the_goal_and_hover_never_does(task):
    p = params(trials_per_split=6)
    x0, theta = sample_starts(task, SETUP, p, np.random.default_rng(1), 6)
    good = fly_trials(Privileged(x0, theta, task.target), task, SETUP, p, x0, theta, name="privileged", split="easy")
    hover = fly_trials(Hover(), task, SETUP, p, x0, theta, name="hover", split="easy")
    assert sum(t.reached_goal for t in good) >= 5
    assert all(t.outcome == "goal" and t.time_to_goal is not None for t in good if t.reached_goal)
    assert not any(t.reached_goal for t in hover)
    for trials in (good, hover):
        assert all(t.outcome in OUTCOMES for t in trials)
        only = next(iter(summarize(trials)["easy"].values()))
        assert sum(r["k"] for r in only["outcomes"].values()) == len(trials)  # outcomes partition the trials


def test_the_controller_never_receives_xy_position(task):
    p = params(duration_s=0.5)
    x0, theta = sample_starts(task, SETUP, p, np.random.default_rng(2), 3)
    spy = Spy()
    fly_trials(spy, task, SETUP, p, x0, theta)
    assert len(spy.seen) == 10
    for obs in spy.seen:
        assert tuple(obs) == OBS_KEYS and not {"position", "x", "p", "state"} & set(obs)
        assert obs["velocity"].shape == (3, 3) and obs["quat"].shape == (3, 4) and obs["altitude"].shape == (3,)
        assert obs["semantic"] is None or obs["semantic"].shape == (3, 18, 32)
        assert obs["image"].shape == (3, 3, 18, 32) and obs["image"].dtype == np.uint8
    # 12 Hz perception inside the 20 Hz loop, phase-locked to t = 0: frames at 0, 1/12, 2/12, ... s, each on the
    # first control step at or after it; the steps in between get no frame (and nothing is rendered for them).
    assert [k for k, obs in enumerate(spy.seen) if obs["semantic"] is not None] == [0, 2, 4, 5, 7, 9]
    np.testing.assert_allclose(spy.seen[0]["altitude"], -x0[:, 2])
    assert spy.seen[0]["semantic"].max() > 0.5  # the query is in view at the start


def test_flying_into_the_wall_is_a_collision(task):
    x0 = np.zeros((2, 10))
    x0[:, :3] = [[3.5, 0.0, -1.2], [3.5, 1.0, -1.2]]
    x0[:, 6:10] = quat_from_euler(0.0, 0.0, 0.0)  # facing +x, the wall at x = 5.5

    class Dive(Hover):
        def act(self, state, obs):
            u = np.tile([DRONE.hover_thrust / np.cos(0.3), 0.0, 0.0, 0.0], (2, 1))
            pitch = np.arcsin(np.clip(2 * (obs["quat"][:, 3] * obs["quat"][:, 1]), -1, 1))
            u[:, 2] = 4.0 * (-0.3 - pitch)  # hold 17 deg nose-down: accelerate into the wall
            return state, u

    trials = fly_trials(Dive(), task, SETUP, params(), x0, np.tile(DRONE.theta, (2, 1)))
    for t in trials:
        assert t.collision and t.outcome == "collision" and t.end_reason == "collision"
        assert t.duration < 4.0 and t.positions[-1, 0] > 5.5 - 0.2 - 0.1


def test_baseline_flies_towards_a_visible_target_and_beats_hovering(task):
    ctrl = BaselineController(BaselineParams(stop_fraction=0.25), DRONE, CAMERA)
    trials = evaluate({"baseline": ctrl, "hover": Hover()}, {"easy": [task]}, SETUP, params())
    base = [t for t in trials if t.controller == "baseline"]
    hover = [t for t in trials if t.controller == "hover"]
    assert len(base) == len(hover) == 4
    np.testing.assert_allclose([t.positions[0] for t in base], [t.positions[0] for t in hover])  # paired starts
    assert all(t.final_distance < t.distance[0] - 1.0 for t in base)
    assert sum(t.reached_goal for t in base) >= 3 > sum(t.reached_goal for t in hover)
    assert not any(t.collision for t in base)


@pytest.fixture(scope="module")
def flown(task):
    ctrl = BaselineController(BaselineParams(stop_fraction=0.25), DRONE, CAMERA)
    return evaluate({"baseline": ctrl, "hover": Hover()}, {"easy": [task], "hard": [task]}, SETUP,
                    params(trials_per_split=2, batch_size=2, duration_s=3.0))


def test_reports_write_valid_files(flown, task, tmp_path: Path):
    files = write_report(flown, tmp_path, {"open": task.scene}, fps=20.0, extra={"note": "test"})
    doc = json.loads(Path(files["json"][0]).read_text())
    assert doc["note"] == "test" and len(doc["trials"]) == len(flown)
    assert set(doc["summary"]) == {"easy", "hard"} and set(doc["summary"]["easy"]) == {"baseline", "hover"}
    assert doc["summary"] == json.loads(json.dumps(summarize(flown)))
    md = Path(files["markdown"][0]).read_text()
    assert md.count("| easy | baseline |") == 1 and md.count("| hard | hover |") == 1
    for png in files["bars"] + files["trajectories"]:
        assert Path(png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(files["trajectories"]) == 2
    mp4 = Path(files["video"][0]).read_bytes()
    assert len(mp4) > 1000 and mp4[4:8] == b"ftyp"
    assert "| easy | baseline |" in markdown_table(summarize(flown))


def test_trials_round_trip_through_disk_without_pickles(flown, tmp_path: Path):
    from singer_core.evaluation import load_trials, save_trials

    save_trials(flown, tmp_path)
    back = load_trials(tmp_path)
    assert len(back) == len(flown) and any(t.video_rgb is not None for t in back)
    for a, b in zip(flown, back):
        for f in dataclasses.fields(a):
            x, y = getattr(a, f.name), getattr(b, f.name)
            if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
                assert x is not None and y is not None and x.dtype == y.dtype, f.name
                np.testing.assert_array_equal(x, y)
            else:
                assert x == y, f.name
    with np.load(tmp_path / "trials.npz", allow_pickle=False) as z:
        assert all(z[k].dtype != object for k in z.files)


def test_a_split_alone_flies_the_same_starts_as_with_others(task):
    hover = {"hover": Hover()}
    both = evaluate(hover, {"easy": [task], "hard": [task]}, SETUP, params(trials_per_split=2, duration_s=0.2))
    alone = evaluate(hover, {"hard": [task]}, SETUP, params(trials_per_split=2, duration_s=0.2))
    np.testing.assert_array_equal([t.positions[0] for t in both if t.split == "hard"], [t.positions[0] for t in alone])
    assert not np.array_equal(both[0].positions[0], alone[0].positions[0])  # each split has its own seed stream


def test_policy_runtime_adapter_flies(task):
    from singer_core.policy import PolicyRuntime, SVNet, SVNetParams

    torch.manual_seed(0)
    net = SVNet(SVNetParams(image_height=18, image_width=32, vision_pool=[2, 4], dropout=0.0)).eval()
    p = params(duration_s=0.5)
    x0, theta = sample_starts(task, SETUP, p, np.random.default_rng(4), 2)
    trials = fly_trials(PolicyController(PolicyRuntime(net)), task, SETUP, p, x0, theta, name="policy")
    assert len(trials) == 2 and all(t.outcome in OUTCOMES for t in trials)
    wrong = PolicyController(PolicyRuntime(SVNet(SVNetParams(image_height=24, image_width=32)).eval()))
    with pytest.raises(EvaluationError, match="camera.width/height"):
        fly_trials(wrong, task, SETUP, p, x0, theta)


def test_rendering_only_perception_steps_changes_nothing_for_the_policy(task):
    """The policy runtime reads frames on its own 12 Hz clock: a loop that renders every 20 Hz step (perception
    rate 20) and one that renders only the due steps (12, the default) must fly it identically."""
    from dataclasses import replace

    from singer_core.policy import PolicyRuntime, SVNet, SVNetParams

    torch.manual_seed(0)
    net = SVNet(SVNetParams(image_height=18, image_width=32, vision_pool=[2, 4], dropout=0.0)).eval()
    p = params(duration_s=1.0)
    x0, theta = sample_starts(task, SETUP, p, np.random.default_rng(5), 2)
    class Recording(PolicyController):
        def act(self, state, obs):
            state, u = super().act(state, obs)
            commands.append(u.copy())
            return state, u

    flown = []
    for rate in (20.0, 12.0):
        commands: list[np.ndarray] = []
        setup = replace(SETUP, perception=replace(SETUP.perception, rate_hz=rate))
        fly_trials(Recording(PolicyRuntime(net)), task, setup, p, x0, theta, name="policy")
        flown.append(np.stack(commands))
    assert flown[0].shape == flown[1].shape and len(flown[0]) > 5
    np.testing.assert_array_equal(flown[0], flown[1])  # exact: a 10 Hz loop would differ (~1e-6 here)


def test_bad_input_gives_clear_errors(task):
    with pytest.raises(SingerError, match="targets is empty"):
        EvalSplit("easy", [])
    with pytest.raises(ConfigError, match="eval.splits is empty"):
        EvalParams(splits=[])
    with pytest.raises(EvaluationError, match="split 'easy' has no targets"):
        evaluate({"hover": Hover()}, {"easy": []}, SETUP, params())
    with pytest.raises(ConfigError, match="start_distance"):
        sample_starts(task, SETUP, params(start_distance=[1.0, 4.0]), np.random.default_rng(0), 1)

    class Broken(Hover):
        def act(self, state, obs):
            return state, np.zeros((1, 3))

    with pytest.raises(EvaluationError, match="shape"):
        fly_trials(Broken(), task, SETUP, params(), *sample_starts(task, SETUP, params(), np.random.default_rng(0), 1))


def test_default_eval_config_loads_and_names_shipped_labels():
    p = load_group(EvalParams, "eval/default")
    assert isinstance(p, EvalParams) and [s.name for s in p.splits] == ["easy", "medium", "hard"]
    easy = {(t.scene, t.query) for t in p.splits[0].targets}
    training = OmegaConf.load("conf/queries/office.yaml").targets
    assert easy == {(t.scene, t.query) for t in training}
    for split in p.splits:
        for t in split.targets:
            labels = {o.label for o in scene_spec(t.scene).objects}
            assert t.query in labels, (split.name, t)
    assert not {t.scene for t in p.splits[2].targets} & {t.scene for t in training}
    assert not {t.query for s in p.splits[1:] for t in s.targets} & {t.query for t in training}
