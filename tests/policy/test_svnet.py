"""SV-Net modules and the shared feature builder: shapes, the no-x/y rule, feature layout, batching."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from singer_core.data import SingerDataset, WindowDataset
from singer_core.errors import ConfigError
from singer_core.geometry import quat_from_axis_angle, quat_from_euler, quat_mul
from singer_core.policy import (
    FeatureError,
    SVNet,
    SVNetParams,
    WindowBatches,
    collate_items,
    history_delta_steps,
    history_features,
    onboard_from_state,
    policy_inputs,
)
from tests.policy.test_train import make_dataset

CFG = SVNetParams(image_height=24, image_width=32, dropout=0.0)


pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py


def random_model(cfg: SVNetParams = CFG, seed: int = 0) -> SVNet:
    """Untrained model with non-trivial normalisation statistics."""
    torch.manual_seed(seed)
    m = SVNet(cfg).eval()
    g = torch.Generator().manual_seed(seed)
    stats = {n: (torch.randn(d, generator=g), 0.5 + torch.rand(d, generator=g))
             for n, d in (("history", 15 * cfg.history_steps), ("onboard", 8), ("image", 3), ("theta", 2),
                          ("action", 4))}
    m.set_normalization(stats)
    return m


def flight(b: int, k: int = 5, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Random buffered samples: times [B, K+1], states [B, K+1, 10], prev_u [B, K, 4], image [B, 3, 24, 32]."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(np.full((b, k + 1), 0.05), axis=1)
    x = np.concatenate([rng.normal(size=(b, k + 1, 6)),
                        quat_from_euler(*rng.normal(0, 0.3, (3, b, k + 1)))], axis=-1)
    return t, x, rng.normal(size=(b, k, 4)), rng.integers(0, 256, (b, 3, 24, 32), dtype=np.uint8)


def test_shapes_and_image_dtypes():
    m = random_model()
    x = policy_inputs(*flight(6)).to_torch()
    assert x["history"].shape == (6, 75) and x["onboard"].shape == (6, 8) and x["image"].dtype == torch.uint8
    with torch.no_grad():
        u = m(**x)
        assert u.shape == (6, 4) and torch.isfinite(u).all()
        assert m.latent(x["history"]).shape == (6, 8) and m.predict_theta(x["history"]).shape == (6, 2)
        np.testing.assert_allclose(m(x["history"], x["image"].float(), x["onboard"]), u, atol=1e-6)
    full = SVNet(SVNetParams())  # the default 72x128 size builds and runs
    with torch.no_grad():
        out = full(torch.zeros(2, 75), torch.zeros(2, 3, 72, 128, dtype=torch.uint8), torch.zeros(2, 8))
    assert out.shape == (2, 4)


def test_no_xy_position_reaches_the_policy():
    m = random_model()
    t, x, u, img = flight(4)
    moved = x.copy()
    moved[..., 0] += 37.0
    moved[..., 1] -= 11.0
    a, b = policy_inputs(t, x, u, img), policy_inputs(t, moved, u, img)
    np.testing.assert_array_equal(a.history, b.history)
    np.testing.assert_array_equal(a.onboard, b.onboard)
    with torch.no_grad():
        assert torch.equal(m(**a.to_torch()), m(**b.to_torch()))
    higher = x.copy()
    higher[..., 2] -= 1.0  # 1 m higher (z down): the altimeter sees it
    with torch.no_grad():
        assert not torch.equal(m(**a.to_torch()), m(**policy_inputs(t, higher, u, img).to_torch()))
    np.testing.assert_allclose(onboard_from_state(higher)[..., 0], -higher[..., 2], rtol=1e-6)


def test_history_layout_matches_the_definition():
    t = np.array([[0.0, 0.05, 0.12]])
    q0 = quat_from_euler(np.array(0.1), np.array(-0.2), np.array(1.0))
    turn = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), np.array(0.1))
    q1 = quat_mul(q0, turn)  # rotated 0.1 rad about body z
    ob = np.zeros((1, 3, 8))
    ob[0, :, 1:4] = [[1, 2, 3], [1.5, 2, 2], [1.5, 2, 2]]
    ob[0, :, 4:] = [q0, q1, -q1]  # the sign flip of the last sample is the same attitude
    u = np.array([[[0.4, 0.1, 0.2, 0.3], [0.5, 0.0, 0.0, 1.0]]])
    h = history_features(t, ob, u).reshape(2, 15)
    np.testing.assert_allclose(h[:, 0], [0.05, 0.07], atol=1e-7)
    np.testing.assert_allclose(h[0, 1:7], [1.5, 2, 2, 0.5, 0, -1])
    np.testing.assert_allclose(h[0, 7:11], turn, atol=1e-6)
    np.testing.assert_allclose(h[1, 7:11], [0, 0, 0, 1], atol=1e-6)  # no rotation despite q -> -q
    np.testing.assert_allclose(h[:, 11:], u[0])
    with pytest.raises(FeatureError, match="prev_u"):
        history_features(t, ob, u[:, :1])


def test_window_batches_equal_the_window_dataset_items(tmp_path):
    ds = SingerDataset.open(make_dataset(tmp_path, n_rollouts=3))
    ref = WindowDataset(ds, None, history_delta_steps(5), in_memory=True)
    fast = WindowBatches(ds, 5)
    idx = [0, 7, 34, 35, 100, len(ref) - 1]
    a, b = collate_items([ref[i] for i in idx]), fast[idx]
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    # item 0 is anchored K steps into its window: its history ends at that sample
    np.testing.assert_allclose(b["onboard"][0, 1:].numpy(), ds["state"][5, 3:10])


def test_config_validation_names_the_key():
    with pytest.raises(ConfigError, match="train.dropout"):
        SVNetParams(dropout=1.0)
    with pytest.raises(ConfigError, match="train.vision_pool"):
        SVNet(SVNetParams(image_height=8, image_width=8))


def test_input_pool_averages_the_heatmap_before_the_cnn(tmp_path):
    """vision_input_pool=2 equals the unpooled CNN on a 2x2-averaged image; ONNX keeps it; checkpoints check it."""
    from singer_core.policy import export_onnx, onnx_session
    from singer_core.policy.svnet import CheckpointError, load_checkpoint, save_checkpoint

    torch.manual_seed(0)
    pooled = SVNet(SVNetParams(vision_input_pool=2)).eval()
    img = torch.rand(3, 3, 72, 128) * 255
    with torch.no_grad():
        feats = pooled.vision.cnn(img)
        ref = pooled.vision.cnn[1:](torch.nn.functional.avg_pool2d(img, 2))
    assert feats.shape[-2:] == (4, 8)  # 36x64 in: stride-2 stem (18x32), then two 3x3/2 maxpools
    torch.testing.assert_close(feats, ref)
    x = {"history": torch.randn(3, 75), "image": img.round().to(torch.uint8), "onboard": torch.randn(3, 8)}
    sess = onnx_session(export_onnx(pooled, tmp_path / "p.onnx"))
    with torch.no_grad():
        u = pooled(**x).numpy()
    onnx_u = sess.run(["command"], {k: v.numpy() for k, v in x.items()})[0]
    np.testing.assert_allclose(onnx_u, u, atol=1e-4)
    ck = save_checkpoint(pooled, tmp_path / "c.pt", "command", {})
    with pytest.raises(CheckpointError, match="vision_input_pool"):
        load_checkpoint(ck, expected=SVNetParams(vision_input_pool=1))
