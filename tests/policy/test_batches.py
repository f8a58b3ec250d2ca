"""The fast training data path against its readable reference: item tensors vs `WindowBatches`, the batch
order vs the DataLoader samplers it replaced, image statistics vs the per-batch float64 sums, and the
training step's output (pre-normalised tables, pooled pixel sums, channels-last) vs `SVNet.forward` to 1e-5."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import BatchSampler, SubsetRandomSampler

from singer_core.data import SingerDataset
from singer_core.policy import SVNetParams, TrainParams, WindowBatches, read_checkpoint, train
from singer_core.policy.batches import ItemTensors, StageTables, epoch_batches, pool_pixel_sums
from singer_core.policy.svnet import SVNetArch
from singer_core.policy.train import compute_normalization, split_items, stage_tables, step_outputs
from tests.policy.test_svnet import random_model
from tests.policy.test_train import FAST, make_dataset

CPU = torch.device("cpu")


def small_config(pool: int = 2) -> SVNetParams:
    """24x32 heatmaps, one fire stage, a 2x2 feature grid: fits any of the pools tested."""
    return SVNetParams(image_height=24, image_width=32, vision_input_pool=pool, vision_pool=[2, 2], vision_fire=[16],
                       dropout=0.0)


pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py


@pytest.fixture(scope="module")
def ds(tmp_path_factory) -> SingerDataset:
    """12 rollouts of 24x32 heatmaps in shards of 2 windows (so the image table is read in 12 blocks)."""
    return SingerDataset.open(make_dataset(tmp_path_factory.mktemp("batches"), n_rollouts=12))


@pytest.mark.parametrize("pool", [1, 2, 3])
def test_item_tensors_equal_window_batches(ds, pool):
    """Every item's features are WindowBatches' bit for bit; the image table holds exact pixel-block sums
    (pool 3 leaves 2 columns of 32 over, dropped as AvgPool2d drops them)."""
    t, batches = ItemTensors.build(ds, 5, pool), WindowBatches(ds, 5)
    ref_items = len(batches)
    ref = batches[np.arange(ref_items)]
    assert len(t) == ref_items
    for k in ("history", "onboard", "theta", "action"):
        assert torch.equal(getattr(t, k), ref[k]), k
    img = ref["image"].numpy().astype(np.int64)
    h, w = 24 // pool, 32 // pool
    sums = img[:, :, : h * pool, : w * pool].reshape(-1, 3, h, pool, w, pool).sum(axis=(3, 5))
    assert t.image.shape == (ref_items, h, w, 3)
    np.testing.assert_array_equal(t.image.numpy(), sums.transpose(0, 2, 3, 1))
    np.testing.assert_array_equal(t.image_counts.sum(1), [ref_items * 24 * 32] * 3)


def test_stage_one_tables_skip_the_images_but_count_them(ds):
    _, tr, _, _ = split_items(ds, TrainParams(val_fraction=0.25))
    full, light = ItemTensors.build(ds, 5, 2, count=tr), ItemTensors.build(ds, 5, 2, count=tr, images=False)
    assert light.image.shape == (len(full), 0, 0, 3)
    np.testing.assert_array_equal(light.image_counts, full.image_counts)
    assert torch.equal(light.history, full.history)


def reference_normalization(batches: WindowBatches, idx: np.ndarray) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    """The statistics as training computed them before item tensors: float64 sums over batches of 1024."""
    sums, n = {}, {}
    for a in range(0, len(idx), 1024):
        b = batches[idx[a:a + 1024]]
        cols = {"history": b["history"].double(), "onboard": b["onboard"].double(), "theta": b["theta"].double(),
                "action": b["action"].double(),
                "image": (b["image"].double() / 255.0).permute(0, 2, 3, 1).reshape(-1, 3)}
        for k, x in cols.items():
            s = sums.get(k, (0.0, 0.0))
            sums[k] = (s[0] + x.sum(0), s[1] + (x * x).sum(0))
            n[k] = n.get(k, 0) + x.shape[0]
    return {k: ((s1 / n[k]).float(), (s2 / n[k] - (s1 / n[k]) ** 2).clamp_min(0).sqrt().float())
            for k, (s1, s2) in sums.items()}


def test_normalization_equals_the_per_batch_reference(ds):
    _, tr, _, _ = split_items(ds, TrainParams(val_fraction=0.25))
    got = compute_normalization(ItemTensors.build(ds, 5, 2, count=tr), tr)
    want = reference_normalization(WindowBatches(ds, 5), tr)
    assert got.keys() == want.keys()
    for k in got:
        for a, b in zip(got[k], want[k]):
            torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-7, msg=k)
    with pytest.raises(ValueError, match="counted"):
        compute_normalization(ItemTensors.build(ds, 5, 2, count=tr[:5], images=False), tr)


def test_epoch_batches_follow_the_sampler_order_they_replace():
    idx = np.arange(3, 250, 2)
    for batch in (16, 500):  # 500: fewer items than a batch, so the one ragged batch is kept
        ours = [b.tolist() for b in epoch_batches(idx, batch, torch.Generator().manual_seed(7), CPU)]
        ref = list(BatchSampler(SubsetRandomSampler(idx.tolist(), generator=torch.Generator().manual_seed(7)), batch,
                                drop_last=len(idx) >= batch))
        assert ours == ref
    assert [b.tolist() for b in epoch_batches(idx, 50, None, CPU)] == [idx[a:a + 50].tolist() for a in range(0, 124, 50)]
    # a generator drawn on over epochs gives each epoch its own order, as the sampler did
    g, h = torch.Generator().manual_seed(1), torch.Generator().manual_seed(1)
    sampler = SubsetRandomSampler(idx.tolist(), generator=h)
    for _ in range(3):
        assert torch.cat(list(epoch_batches(idx, 1, g, CPU))).tolist() == list(sampler)


@pytest.mark.parametrize("pool", [1, 2])
def test_training_step_equals_the_model_on_raw_inputs(ds, pool):
    """step_outputs (normalised tables, frozen latent, pixel sums, channels-last or not) == SVNet's own path
    from raw inputs to 1e-5, at several batch sizes; the targets are the normalised raw targets."""
    model = random_model(small_config(pool))
    t, ref = ItemTensors.build(ds, 5, pool), WindowBatches(ds, 5)
    cl = random_model(model.cfg).to(memory_format=torch.channels_last)
    for stage in ("history", "command"):
        tables = stage_tables(model, stage, t, CPU, True)
        for idx in (np.array([0]), np.arange(5, 12), np.random.default_rng(0).choice(len(t), 64, replace=False)):
            b = ref[idx]
            with torch.no_grad():
                if stage == "history":
                    want, target = model.theta_normalized(b["history"]), model.normalize_target("theta", b["theta"])
                else:
                    want = model.command_normalized(b["history"], b["image"], b["onboard"])
                    target = model.normalize_target("action", b["action"])
                for m, channels_last in ((model, False), (model, True), (cl, True)):
                    pred, tgt = step_outputs(m, stage, tables, torch.as_tensor(idx), channels_last)
                    torch.testing.assert_close(pred, want, rtol=0, atol=1e-5)
                    torch.testing.assert_close(tgt, target, rtol=0, atol=1e-6)
    raw = {k: v for k, v in ref[np.arange(8)].items() if k in ("history", "image", "onboard")}
    with torch.no_grad():  # SVNet.forward itself (the exported path), channels-last weights vs NCHW
        torch.testing.assert_close(cl(**raw), model(**raw), rtol=0, atol=1e-5)


def test_pooled_pixel_sums_equal_pooling_the_normalised_image():
    model = random_model(small_config())
    img = torch.randint(0, 256, (9, 3, 24, 32), dtype=torch.uint8)
    want = torch.nn.functional.avg_pool2d(model.image_normalized(img), 2)
    got = model.image_from_pixel_sums(torch.from_numpy(pool_pixel_sums(img.numpy(), 2)))
    torch.testing.assert_close(got, want, rtol=0, atol=2e-6)
    assert got.is_contiguous(memory_format=torch.channels_last)


def test_train_params_own_no_copy_of_the_network_fields():
    """TrainParams inherits SVNetArch: every network field reaches the model config, none is listed twice."""
    arch = {f for f in SVNetArch.__dataclass_fields__}
    assert arch < set(TrainParams.__dataclass_fields__) and arch < set(SVNetParams.__dataclass_fields__)
    p = TrainParams(latent_dim=4, vision_fire=[8], vision_hidden=[16], history_hidden=[12], dropout=0.3)
    cfg = p.model_config(24, 32)
    assert cfg.to_dict() == {**SVNetArch(**p.arch_dict()).arch_dict(), "image_height": 24, "image_width": 32,
                             "command_input": "vision"}
    assert (cfg.latent_dim, cfg.vision_fire, cfg.dropout) == (4, [8], 0.3)


def test_channels_last_and_nchw_training_agree(ds, tmp_path: Path):
    """The memory format changes no result: a few steps of both stages, same seed, give the same losses."""
    p = TrainParams(epochs_history=2, epochs_command=2, max_batches_per_epoch=3, **{**FAST, "batch_size": 16})
    runs = [train(ds, TrainParams(**{**p.__dict__, "channels_last": cl}), tmp_path / str(cl)) for cl in (True, False)]
    for a, b in zip(*(r.history for r in runs)):
        assert a["stage"] == b["stage"]
        np.testing.assert_allclose([a["train_loss"], a["val_loss"]], [b["train_loss"], b["val_loss"]], rtol=1e-4)
    sd = [read_checkpoint(r.checkpoints["command"])["state_dict"] for r in runs]
    assert all(v.is_contiguous() for v in sd[0].values())  # checkpoints hold NCHW tensors whatever trained them
    assert all(torch.allclose(sd[0][k], sd[1][k], atol=1e-4) for k in sd[0])


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("on_device", [True, False])
def test_cuda_tables_give_the_cpu_step(ds, on_device):
    """Tables on the GPU or pinned on the host (async whole-batch copies): the step's output equals the CPU's."""
    model = random_model(small_config())
    gpu = random_model(model.cfg).cuda()
    t = ItemTensors.build(ds, 5, 2)
    for stage in ("history", "command"):
        cpu_t, gpu_t = stage_tables(model, stage, t, CPU, True), stage_tables(gpu, stage, t, torch.device("cuda"), on_device)
        assert isinstance(gpu_t, StageTables) and gpu_t.pinned == (not on_device)
        assert gpu_t.vec.is_cuda == on_device and (not gpu_t.pinned or gpu_t.vec.is_pinned())
        for idx in epoch_batches(np.arange(len(t)), 32, torch.Generator().manual_seed(0), torch.device("cuda"),
                                 on_host=gpu_t.pinned):
            with torch.no_grad():
                want = step_outputs(model, stage, cpu_t, idx.cpu())[0]
                got = step_outputs(gpu, stage, gpu_t, idx)[0]
            torch.testing.assert_close(got.cpu(), want, rtol=0, atol=1e-4)
