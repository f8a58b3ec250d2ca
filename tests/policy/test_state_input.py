"""The state variant of SV-Net (the `policy_state` rung): the body-frame goal, the network, its ONNX export,
the on-board runtime with a goal input, and its training from the vision chain's history encoder."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from singer_core.data import SingerDataset
from singer_core.errors import SingerError
from singer_core.geometry import quat_from_euler, quat_rotate
from singer_core.policy import (
    PolicyRuntime,
    PolicyRuntimeError,
    SVNetParams,
    TrainParams,
    export_onnx,
    load_checkpoint,
    onnx_parity_and_latency,
    onnx_session,
    read_checkpoint,
    train,
)
from singer_core.policy.export import STATE_INPUT_NAMES, example_inputs
from singer_core.policy.state_input import StateInputError, goal_in_body
from singer_core.policy.svnet import StateSVNet, make_svnet
from singer_core.policy.train import split_items
from tests.policy.test_svnet import CFG, random_model
from tests.policy.test_train import FAST, make_dataset

pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py
STATE_CFG = SVNetParams(**{**CFG.to_dict(), "command_input": "state"})


def state_model(seed: int = 0) -> StateSVNet:
    """An untrained state model with the vision model's history statistics and its own goal statistics."""
    m = StateSVNet.from_history(random_model(seed=seed))
    g = torch.Generator().manual_seed(seed + 1)
    m.set_normalization({"goal": (torch.randn(3, generator=g), 0.5 + torch.rand(3, generator=g))})
    return m.eval()


def test_goal_in_body_undoes_a_known_rotation():
    p = np.array([1.0, 2.0, -1.5])
    yaw90 = quat_from_euler(0.0, 0.0, np.pi / 2)  # body x (forward) along world +y, body y (right) along world -x
    x = np.concatenate([p, [0.3, 0.0, 0.0], yaw90])
    np.testing.assert_allclose(goal_in_body(x, p + [0.0, 3.0, 0.0]), [3.0, 0.0, 0.0], atol=1e-6)  # straight ahead
    np.testing.assert_allclose(goal_in_body(x, p + [1.0, 0.0, 0.0]), [0.0, -1.0, 0.0], atol=1e-6)  # on the left
    np.testing.assert_allclose(goal_in_body(x, p + [0.0, 0.0, 2.0]), [0.0, 0.0, 2.0], atol=1e-6)  # below (z down)
    pitch_up = quat_from_euler(0.0, np.pi / 2, 0.0)  # nose up 90°: the object ahead at the drone's height is below it
    np.testing.assert_allclose(goal_in_body(np.concatenate([p, [0, 0, 0], pitch_up]), p + [2.0, 0.0, 0.0]),
                               [0.0, 0.0, 2.0], atol=1e-6)
    rng = np.random.default_rng(0)  # batched: rotating back into the world and adding p gives the centroid
    xs = np.concatenate([rng.normal(size=(7, 6)), quat_from_euler(*rng.uniform(-np.pi, np.pi, (3, 7)))], axis=1)
    c = rng.normal(size=(7, 3))
    g = goal_in_body(xs, c)
    assert g.shape == (7, 3) and g.dtype == np.float32
    np.testing.assert_allclose(quat_rotate(xs[:, 6:10], g) + xs[:, :3], c, atol=1e-5)
    np.testing.assert_allclose(goal_in_body(xs, c[0]), goal_in_body(xs, np.tile(c[0], (7, 1))))  # one centroid for all
    with pytest.raises(StateInputError, match=r"state \[..., 10\]"):
        goal_in_body(xs[:, :8], c)


def test_state_model_reads_the_goal_and_keeps_the_history_encoder():
    vision = random_model()
    m = state_model()
    assert m.vision is None and "image" not in m.normalized and "goal_mean" in dict(m.named_buffers())
    for k, v in vision.history.state_dict().items():
        assert torch.equal(m.history.state_dict()[k], v)
    assert torch.equal(m.onboard_mean, vision.onboard_mean) and torch.equal(m.action_std, vision.action_std)
    assert m.command[0].in_features == 8 + CFG.latent_dim + 3  # onboard, z, goal: no vision feature
    feeds = {k: torch.from_numpy(v) for k, v in example_inputs(m, 4).items()}
    assert set(feeds) == set(STATE_INPUT_NAMES)
    with torch.no_grad():
        u = m(feeds["history"], feeds["goal"], feeds["onboard"])
        moved = m(feeds["history"], feeds["goal"] + torch.tensor([2.0, 0.0, 0.0]), feeds["onboard"])
    assert u.shape == (4, 4) and torch.isfinite(u).all() and not torch.allclose(u, moved)  # the goal matters
    assert isinstance(make_svnet(STATE_CFG), StateSVNet) and not isinstance(make_svnet(CFG), StateSVNet)
    with pytest.raises(SingerError, match="make_svnet"):
        StateSVNet(CFG)


def test_state_onnx_matches_torch_and_the_runtime_feeds_the_goal(tmp_path):
    m = state_model()
    path = export_onnx(m, tmp_path / "state.onnx")
    sess = onnx_session(path)
    assert [i.name for i in sess.get_inputs()] == list(STATE_INPUT_NAMES)
    for b in (1, 5):
        feeds = example_inputs(m, b, seed=b)
        with torch.no_grad():
            ref = m(*(torch.from_numpy(feeds[k]) for k in STATE_INPUT_NAMES)).numpy()
        assert np.abs(sess.run(["command"], feeds)[0] - ref).max() <= 1e-4
    assert onnx_parity_and_latency(m, path, batch=4, iters=3, warmup=1, tol=1e-4).max_abs_diff <= 1e-4

    rts = [PolicyRuntime(m), PolicyRuntime(sess)]  # torch and ONNX through the same loop agree
    assert all(rt.cfg.command_input == "state" for rt in rts)
    states = [rt.reset(3) for rt in rts]
    rng = np.random.default_rng(2)
    for i in range(6):
        x = np.concatenate([rng.normal(size=(3, 6)), np.tile([0.0, 0, 0, 1], (3, 1))], axis=1)
        goal = rng.normal(size=(3, 3))
        out = [rt.step(s, x, None, 0.05 * i, goal=goal) for rt, s in zip(rts, states)]
        states = [o[0] for o in out]
        np.testing.assert_allclose(out[0][1], out[1][1], atol=1e-4)
    with pytest.raises(PolicyRuntimeError, match="needs goal"):
        rts[1].step(rts[1].reset(3), x, None, 0.0)
    with pytest.raises(PolicyRuntimeError, match="reads the heatmap"):
        PolicyRuntime(random_model()).step(rts[0].reset(3), x, None, 0.0, goal=goal)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Stage 1 on the synthetic dataset, then the state variant's stage 2 from its checkpoint."""
    root = tmp_path_factory.mktemp("state-train")
    data = make_dataset(root, n_rollouts=32)
    params = TrainParams(epochs_history=3, epochs_command=6, **FAST)
    stage1 = train(data, params, root / "s1", stages=("history",))
    goals = {("office", "red ball"): [2.0, -1.0, -1.0]}
    res = train(data, params, root / "s2", stages=("command",), history_checkpoint=stage1.checkpoints["history"],
                goals=goals)
    return data, params, stage1, res, goals


def test_state_training_learns_from_the_same_data_with_the_history_frozen(trained):
    data, params, stage1, res, goals = trained
    losses = [h["train_loss"] for h in res.history]
    assert res.config["command_input"] == "state" and losses[-1] < 0.7 * losses[0], losses
    model, info = load_checkpoint(res.checkpoints["command"])
    assert isinstance(model, StateSVNet) and info["config"]["command_input"] == "state"
    before = read_checkpoint(stage1.checkpoints["history"])["state_dict"]
    after = read_checkpoint(res.checkpoints["command"])["state_dict"]
    frozen = [k for k in before if k.startswith(("history.", "theta_head.", "history_", "theta_", "onboard_"))]
    assert frozen and all(torch.equal(before[k], after[k]) for k in frozen)
    assert not any(k.startswith("vision.") for k in after)
    # the goal statistics are those of the training split's body-frame goals
    ds = SingerDataset.open(data)
    items, tr, _, _ = split_items(ds, params)
    states = ds["state"][...][items.anchors[tr]]
    g = goal_in_body(states, np.array(goals[("office", "red ball")]))
    np.testing.assert_allclose(model.goal_mean.numpy(), g.mean(0), rtol=1e-4, atol=1e-5)


def test_state_training_names_a_target_without_a_centroid(trained, tmp_path):
    data, params, stage1, _, _ = trained
    with pytest.raises(SingerError, match="query 'red ball' in scene 'office' but no centroid"):
        train(data, params, tmp_path, stages=("command",), history_checkpoint=stage1.checkpoints["history"],
              goals={("office", "potted plant"): [0.0, 0.0, 0.0]})
