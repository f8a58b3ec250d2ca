"""Deployment path: ONNX export parity with onnxruntime, and the on-board runtime loop."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from singer_core.data import SingerDataset, WindowDataset
from singer_core.policy import (
    PolicyRuntime,
    PolicyRuntimeError,
    RuntimeParams,
    collate_items,
    export_onnx,
    history_delta_steps,
    onnx_parity_and_latency,
    onnx_session,
)
from singer_core.policy.export import INPUT_NAMES, example_inputs
from tests.policy.test_svnet import random_model
from tests.policy.test_train import make_dataset

pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    model = random_model()
    path = export_onnx(model, tmp_path_factory.mktemp("onnx") / "policy.onnx")
    return model, path


@pytest.mark.parametrize("image_dtype", ["uint8", "float32"])
def test_onnx_matches_torch_for_any_batch(exported, tmp_path, image_dtype):
    model, path = exported
    if image_dtype != "uint8":
        path = export_onnx(model, tmp_path / "float.onnx", image_dtype=image_dtype)
    sess = onnx_session(path)
    assert [i.name for i in sess.get_inputs()] == list(INPUT_NAMES)
    for b in (1, 5):
        feeds = example_inputs(model, b, seed=b, image_dtype=image_dtype)
        with torch.no_grad():
            ref = model(*(torch.from_numpy(feeds[k]) for k in INPUT_NAMES)).numpy()
        got = sess.run(["command"], feeds)[0]
        assert got.shape == (b, 4)
        assert np.abs(got - ref).max() <= 1e-4


def test_parity_and_latency_report(exported):
    model, path = exported
    rep = onnx_parity_and_latency(model, path, batch=4, iters=5, warmup=1, tol=1e-4)
    assert rep.max_abs_diff <= 1e-4 and rep.onnx_ms_median > 0 and rep.torch_ms_p90 >= rep.torch_ms_median


def test_perception_at_12hz_updates_about_every_five_thirds_steps(exported):
    model, _ = exported
    rt = PolicyRuntime(model, RuntimeParams(control_hz=20.0, perception_hz=12.0))
    b, n = 3, 60
    state, obs = rt.reset(b), np.tile(np.array([1.0, 0, 0, 0, 0, 0, 0, 1], np.float32), (b, 1))
    updated, rng = [], np.random.default_rng(0)
    for i in range(n):
        before = state.perception_updates.copy()
        due = rt.needs_frame(state, i * rt.dt)
        state, u = rt.step(state, obs, rng.random((b, 24, 32)), i * rt.dt)
        assert u.shape == (b, 4)
        assert np.array_equal(state.perception_updates - before, due.astype(int))
        updated.append(int(state.perception_updates[0] - before[0]))
    steps = np.flatnonzero(updated)
    assert state.perception_updates.tolist() == [36] * b  # 3 s at 12 Hz
    assert set(np.diff(steps).tolist()) == {1, 2} and abs(np.diff(steps).mean() - 20 / 12) < 0.05
    # no frame when one is due: the image and the due time stay, the next frame is taken
    img = state.image.copy()
    t = n * rt.dt
    while not rt.needs_frame(state, t).all():
        state, _ = rt.step(state, obs, None, t)
        t += rt.dt
    state, _ = rt.step(state, obs, None, t)
    assert np.array_equal(state.image, img) and rt.needs_frame(state, t + rt.dt).all()


def test_normalizer_is_monotone_over_a_flight(exported):
    model, _ = exported
    rt = PolicyRuntime(model, RuntimeParams(perception_hz=20.0))
    state, obs = rt.reset(1), np.array([[1.0, 0, 0, 0, 0, 0, 0, 1]], np.float32)
    frame = np.full((1, 24, 32), 0.1, np.float32)
    frame[0, 3, 4] = 0.5
    his, pixel = [], []
    for i, peak in enumerate([0.5, 0.3, 2.0, 1.0, 0.5]):
        f = frame.copy()
        f[0, 3, 4] = peak
        state, _ = rt.step(state, obs, f, i * rt.dt)
        his.append(float(state.normalizer.hi[0]))
        pixel.append(state.image[0, :, 10, 10].copy())
    assert his == [0.5, 0.5, 2.0, 2.0, 2.0]
    # the background score 0.1 is drawn dimmer once a brighter peak has been seen, and never brighter again
    assert not np.array_equal(pixel[1], pixel[2]) and np.array_equal(pixel[2], pixel[4])


def test_live_features_equal_training_features(tmp_path, exported):
    model, _ = exported
    ds = SingerDataset.open(make_dataset(tmp_path, n_rollouts=2))
    items = WindowDataset(ds, None, history_delta_steps(5), in_memory=True)
    rt = PolicyRuntime(model, RuntimeParams(perception_hz=20.0))
    arr = ds.load(("state", "semantic", "action", "t", "rollout_id"))
    anchors = {int(a): i for i, a in enumerate(items.anchors)}
    state, checked = rt.reset(1), 0
    for s in np.flatnonzero(arr["rollout_id"] == 1):  # the second rollout, flown from its start
        state = rt.observe(state, arr["state"][s:s + 1], arr["semantic"][s:s + 1], arr["t"][s])
        if s in anchors:
            live, ref = rt.inputs(state).to_torch(), collate_items([items[anchors[s]]])
            for k in ("history", "onboard", "image"):
                assert torch.equal(live[k], ref[k]), (s, k)
            checked += 1
        state = rt.record(state, arr["action"][s:s + 1])
    assert checked == 70  # two windows of 40 samples, 35 anchors each


def test_runtime_onnx_equals_torch_and_rejects_bad_inputs(exported):
    model, path = exported
    rts = [PolicyRuntime(model), PolicyRuntime(onnx_session(path))]
    states = [rt.reset(3) for rt in rts]
    rng = np.random.default_rng(1)
    for i in range(6):
        x = np.concatenate([rng.normal(size=(3, 6)), np.tile([0.0, 0, 0, 1], (3, 1))], axis=1)
        frame = rng.random((3, 24, 32)) if i % 2 == 0 else None
        out = [rt.step(s, x, frame, 0.05 * i) for rt, s in zip(rts, states)]
        states = [o[0] for o in out]
        np.testing.assert_allclose(out[0][1], out[1][1], atol=1e-4)
    np.testing.assert_allclose(rts[1].initial_command, model.action_mean.numpy(), rtol=1e-6)
    with pytest.raises(PolicyRuntimeError, match="semantic frame must be"):
        rts[0].step(rts[0].reset(3), x, np.zeros((3, 10, 10)), 0.0)
    with pytest.raises(PolicyRuntimeError, match="onboard_obs"):
        rts[0].step(rts[0].reset(3), x[:, :5], None, 0.0)
    with pytest.raises(PolicyRuntimeError, match="t must increase"):
        rts[0].step(states[0], x, None, 0.0)
