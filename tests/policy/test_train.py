"""Two-stage training on a tiny synthetic dataset flown with the real dynamics: learning, freezing,
splits, determinism, checkpoints and the errors for mismatched checkpoints or data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from singer_core.data import DatasetParams, ShardWriter, SingerDataset, finalize_dataset
from singer_core.dynamics import rk4_step
from singer_core.errors import ConfigError
from singer_core.geometry import quat_from_euler, quat_to_euler
from singer_core.perception import RunningNormalizer, turbo
from singer_core.policy import (
    CheckpointError,
    SVNetParams,
    TrainParams,
    load_checkpoint,
    read_checkpoint,
    train,
)
from singer_core.policy.train import split_items
from tests.configs import load_group

ROOT = Path(__file__).resolve().parents[2]
G, DT = 9.81, 0.05
FAST = dict(batch_size=64, lr=3e-3, val_fraction=0.25, dropout=0.0, vision_hidden=[64, 32], vision_dim=16,
            vision_fire=[16, 16], vision_stem=8, cpu_threads=1)


def make_dataset(root: Path, n_rollouts: int = 64, h: int = 24, w: int = 32, seed: int = 0) -> Path:
    """Rollouts of 2 windows (80 samples at 20 Hz) flown with rk4_step under a synthetic "expert".

    θ is recoverable from the history: r = k_th/m ~ U(12, 30), m = 0.5 + r/30, k_th = r m (so both
    are functions of the observable thrust-to-acceleration ratio). The expert steers its yaw rate
    towards a bright blob in the semantic image and levels roll/pitch; thrust holds altitude. The
    stored image is turbo(running-max-normalised semantic), exactly what the runtime computes.
    """
    params = DatasetParams(image_height=h, image_width=w, shard_windows=2, compression_level=1)
    rng = np.random.default_rng(seed)
    n_steps = 2 * params.steps
    r = rng.uniform(12.0, 30.0, n_rollouts)
    theta = np.stack([0.5 + r / 30.0, r * (0.5 + r / 30.0)], axis=1)
    x = np.zeros((n_rollouts, 10))
    x[:, :2] = rng.uniform(-3, 3, (n_rollouts, 2))
    x[:, 2] = -1.5
    x[:, 3:6] = rng.normal(0, 0.3, (n_rollouts, 3))
    x[:, 6:] = quat_from_euler(*rng.normal(0, 0.1, (2, n_rollouts)), rng.uniform(-np.pi, np.pi, n_rollouts))
    col = rng.uniform(0, w, n_rollouts)
    yy, xx = np.mgrid[0:h, 0:w]
    norm, nstate = RunningNormalizer("max"), RunningNormalizer("max").initialize_state(n_rollouts)
    rec = {k: [] for k in ("state", "action", "semantic", "image")}
    for i in range(n_steps):
        col = np.clip(col + rng.normal(0, 2.0, n_rollouts), 0, w - 1)
        amp = 0.2 + 0.8 * i / n_steps
        sem = amp * np.exp(-((xx - col[:, None, None]) ** 2 + (yy - h / 2) ** 2) / 8.0)
        sem = (sem + 0.02 * rng.random((n_rollouts, h, w))).astype(np.float16)
        nstate, y = norm.normalize(nstate, sem.astype(np.float32))
        roll, pitch, _ = np.moveaxis(quat_to_euler(x[:, 6:]), -1, 0)
        u = np.stack([np.clip(G / r * (1.0 + 0.3 * x[:, 5]) + rng.normal(0, 0.02, n_rollouts), 0.05, 1.0),
                      -2.0 * roll + rng.normal(0, 0.05, n_rollouts), -2.0 * pitch + rng.normal(0, 0.05, n_rollouts),
                      3.0 * (col / w - 0.5)], axis=1)
        rec["state"].append(x.copy())
        rec["action"].append(u)
        rec["semantic"].append(sem)
        rec["image"].append(np.moveaxis(turbo(y), -1, 1))
        x = rk4_step(x, u, theta, DT, 5, G)
    batch = {k: np.stack(v, axis=1).reshape(n_rollouts * n_steps, *v[0].shape[1:]) for k, v in rec.items()}
    rollout = np.repeat(np.arange(n_rollouts), n_steps)
    batch.update(theta=np.repeat(theta, n_steps, axis=0), t=np.tile(np.arange(n_steps) * DT, n_rollouts),
                 scene_id=np.zeros_like(rollout), query_id=np.zeros_like(rollout), tree_id=np.zeros_like(rollout),
                 branch_id=rollout // 2, rollout_id=rollout)
    staging = root / f"staging-{h}x{w}"
    ShardWriter(staging, params).write(0, batch, {0: "office"}, {0: "red ball"})
    return finalize_dataset(staging, root / f"ds-{h}x{w}.zarr", params, {"synthetic": True})


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("policy-data"))


@pytest.fixture(scope="module")
def stage1(data, tmp_path_factory):
    """Stage 1 trained once for the tests below."""
    params = TrainParams(epochs_history=25, epochs_command=0, **FAST)
    calls = []
    res = train(data, params, tmp_path_factory.mktemp("stage1"), stages=("history",),
                on_epoch=lambda s, e, m: calls.append((s, e, m)))
    return params, res, calls


def test_yaml_loads_into_train_params_and_bad_values_name_the_key():
    p = load_group(TrainParams, "train/default")
    assert isinstance(p, TrainParams) and p.lr == 1e-4 and p.batch_size == 64 and p.history_steps == 5
    with pytest.raises(ConfigError, match="train.lr"):
        TrainParams(lr=-1.0)
    with pytest.raises(ConfigError, match="train.dropout"):
        TrainParams(dropout=1.5)


def test_split_keeps_each_rollout_on_one_side(data):
    ds = SingerDataset.open(data)
    items, tr, va, _ = split_items(ds, TrainParams(val_fraction=0.25))
    rollout = items.window_ids["rollout_id"][items.anchor_window]
    assert len(tr) and len(va) and not set(rollout[tr]) & set(rollout[va])
    assert len(tr) + len(va) == len(items)


def test_stage1_learns_theta_and_reports_every_epoch(stage1, data):
    params, res, calls = stage1
    val = [h["val_loss"] for h in res.history]
    assert [e for _, e, _ in calls] == list(range(25)) and all(s == "history" for s, _, _ in calls)
    assert res.best_val_loss["history"] == min(val)
    assert min(val) < 0.25 * val[0] and min(val) < 0.2, val  # normalised MSE: ~1 means "predicts the mean"
    assert res.samples_per_s["history"] > 0
    # the statistics come from the training split only
    model, _ = load_checkpoint(res.checkpoints["history"])
    ds = SingerDataset.open(data)
    items, tr, _, _ = split_items(ds, params)
    theta = ds["theta"][...][items.anchors[tr]]
    np.testing.assert_allclose(model.theta_mean.numpy(), theta.mean(0), rtol=1e-5)


def test_stage2_drops_loss_and_leaves_history_untouched(stage1, data, tmp_path):
    params, res1, _ = stage1
    p2 = TrainParams(**{**params.__dict__, "epochs_command": 4, "max_batches_per_epoch": 25})
    res = train(data, p2, tmp_path, stages=("command",), history_checkpoint=res1.checkpoints["history"])
    losses = [h["train_loss"] for h in res.history]
    assert losses[-1] < 0.6 * losses[0], losses
    assert res.best_val_loss["command"] < 0.7
    before = read_checkpoint(res1.checkpoints["history"])["state_dict"]
    after = read_checkpoint(res.checkpoints["command"])["state_dict"]
    frozen = [k for k in before if k.startswith(("history.", "theta_head.", "history_", "theta_"))]
    assert frozen and all(torch.equal(before[k], after[k]) for k in frozen)
    assert not all(torch.equal(before[k], after[k]) for k in before if k.startswith("command."))


def test_same_seed_gives_identical_weights(data, tmp_path):
    p = TrainParams(epochs_history=1, epochs_command=1, max_batches_per_epoch=3, **FAST)
    sd = [read_checkpoint(train(data, q, tmp_path / str(i)).checkpoints["command"])["state_dict"]
          for i, q in enumerate((p, p, TrainParams(**{**p.__dict__, "seed": 1})))]
    assert all(torch.equal(sd[0][k], sd[1][k]) for k in sd[0])
    assert not all(torch.equal(sd[0][k], sd[2][k]) for k in sd[0])


def test_a_seed_gives_one_model_whatever_else_draws_from_torchs_global_generator(data, tmp_path):
    """Training shares its process with other stages (they build networks, which draws from torch's global
    generator): with dropout on, draws made between its epochs must not change the weights."""
    p = TrainParams(epochs_history=2, epochs_command=2, max_batches_per_epoch=3, **{**FAST, "dropout": 0.3})
    sd = []
    for i, draws in enumerate((0, 1000)):
        torch.manual_seed(100 + i)
        res = train(data, p, tmp_path / str(i), on_epoch=lambda *_, n=draws: torch.rand(n))
        sd.append(read_checkpoint(res.checkpoints["command"])["state_dict"])
    assert all(torch.equal(sd[0][k], sd[1][k]) for k in sd[0])


def test_checkpoint_round_trip_with_weights_only(stage1, data):
    _, res, _ = stage1
    raw = torch.load(res.checkpoints["history"], weights_only=True)
    assert raw["stage"] == "history" and raw["config"]["image_height"] == 24
    model, info = load_checkpoint(res.checkpoints["history"])
    again, _ = load_checkpoint(res.checkpoints["history"], expected=SVNetParams(**info["config"]))
    hist = torch.randn(7, 75) * model.history_std + model.history_mean
    assert torch.equal(model.predict_theta(hist), again.predict_theta(hist))


def test_wrong_architecture_checkpoint_is_a_clear_error(stage1, data, tmp_path):
    params, res, _ = stage1
    cfg = SVNetParams(**{**read_checkpoint(res.checkpoints["history"])["config"], "vision_dim": 64})
    with pytest.raises(CheckpointError, match=r"trained with vision width 16, config asks 64 \(train.vision_dim\); re"):
        load_checkpoint(res.checkpoints["history"], expected=cfg)
    with pytest.raises(CheckpointError, match="history latent width 8, config asks 4"):
        train(data, TrainParams(**{**params.__dict__, "latent_dim": 4}), tmp_path, stages=("command",),
              history_checkpoint=res.checkpoints["history"])
    with pytest.raises(CheckpointError, match="split"):
        train(data, TrainParams(**{**params.__dict__, "seed": 5}), tmp_path, stages=("command",),
              history_checkpoint=res.checkpoints["history"])


def test_dataset_image_size_mismatch_is_a_clear_error(stage1, tmp_path):
    params, res, _ = stage1
    other = make_dataset(tmp_path, n_rollouts=4, h=16, w=24)
    with pytest.raises(CheckpointError, match="takes 24x32 images, but 16x24"):
        train(other, params, tmp_path / "out", stages=("command",), history_checkpoint=res.checkpoints["history"])


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_training_gives_a_checkpoint_that_matches_on_cpu(data, tmp_path):
    p = TrainParams(epochs_history=3, epochs_command=2, max_batches_per_epoch=10, **FAST)
    res = train(data, p, tmp_path, device="cuda")
    stage1 = [h["train_loss"] for h in res.history if h["stage"] == "history"]
    assert stage1[-1] < stage1[0] and all(np.isfinite(h["val_loss"]) for h in res.history)
    cpu, _ = load_checkpoint(res.checkpoints["command"])
    gpu, _ = load_checkpoint(res.checkpoints["command"])
    gpu = gpu.cuda()
    g = torch.Generator().manual_seed(0)
    x = (torch.randn(16, 75, generator=g) * cpu.history_std + cpu.history_mean,
         torch.randint(0, 256, (16, 3, 24, 32), generator=g, dtype=torch.uint8),
         torch.randn(16, 8, generator=g) * cpu.onboard_std + cpu.onboard_mean)
    with torch.no_grad():
        np.testing.assert_allclose(gpu(*(t.cuda() for t in x)).cpu(), cpu(*x), atol=1e-4)


def test_warm_start_keeps_every_weight_and_the_statistics_then_trains_from_there(stage1, data, tmp_path):
    """DAgger's next round (init_checkpoint): on other data, the run starts from the checkpoint's weights and keeps its
    normalisation (a fresh run would take the new data's), so one epoch lands near where the first run ended."""
    params, res1, _ = stage1
    p2 = TrainParams(**{**params.__dict__, "epochs_command": 4, "max_batches_per_epoch": 25})
    first = train(data, p2, tmp_path / "bc", stages=("command",), history_checkpoint=res1.checkpoints["history"])
    other = make_dataset(tmp_path / "other", n_rollouts=32, seed=1)
    zero = TrainParams(**{**params.__dict__, "epochs_history": 0, "epochs_command": 0})
    warm0 = train(other, zero, tmp_path / "w0", stages=("history",), init_checkpoint=first.checkpoints["command"])
    a = read_checkpoint(first.checkpoints["command"])["state_dict"]
    b = read_checkpoint(warm0.checkpoints["history"])["state_dict"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    cold0 = train(other, zero, tmp_path / "c0", stages=("history",))
    c = read_checkpoint(cold0.checkpoints["history"])["state_dict"]
    stats = [k for k in a if k.endswith(("_mean", "_std"))]
    assert stats and any(not torch.equal(a[k], c[k]) for k in stats)  # the fresh run took the new data's statistics
    p1 = TrainParams(**{**params.__dict__, "epochs_command": 1, "max_batches_per_epoch": 25})
    warm = train(other, p1, tmp_path / "w1", stages=("command",), history_checkpoint=warm0.checkpoints["history"])
    cold = train(other, p1, tmp_path / "c1")  # both stages from scratch on the same data, same command epochs
    cold_val = [h["val_loss"] for h in cold.history if h["stage"] == "command"]
    assert warm.history[0]["val_loss"] < 0.8 * cold_val[0], (warm.history, cold_val)
