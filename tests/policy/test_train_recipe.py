"""The training recipe's two options: a cosine learning-rate decay per stage (`train.lr_schedule`) and an
exponential moving average of the weights (`train.ema_decay`) that validation, the best-epoch choice and the
checkpoint use, while the optimisation itself is the same as without it."""

from __future__ import annotations

import math

import pytest
import torch

from singer_core.errors import ConfigError
from singer_core.policy import TrainParams, read_checkpoint, train
from singer_core.policy.train import WeightAverage, stage_steps
from tests.policy.test_train import FAST, make_dataset

pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("recipe-data"), n_rollouts=32)


def test_the_average_follows_its_warmed_up_recursion_and_swaps_back():
    p = torch.nn.Parameter(torch.zeros(3))
    ema = WeightAverage([p], decay=0.9)
    want = torch.zeros(3)
    for t in range(1, 30):
        with torch.no_grad():
            p.fill_(float(t))
        ema.update()
        d = min(0.9, (1 + t) / (10 + t))
        want = d * want + (1 - d) * float(t)
    torch.testing.assert_close(ema.shadow[0], want)
    with ema.applied():
        torch.testing.assert_close(p.detach(), want)
    assert torch.equal(p.detach(), torch.full((3,), 29.0))  # the live weights are back


def test_cosine_decays_each_stage_from_lr_to_zero_over_its_steps(data, tmp_path):
    p = TrainParams(epochs_history=3, epochs_command=2, max_batches_per_epoch=4, lr_schedule="cosine", **FAST)
    res = train(data, p, tmp_path)
    for stage, epochs in (("history", 3), ("command", 2)):
        lrs = [h["lr"] for h in res.history if h["stage"] == stage]
        total = stage_steps(res.num_train_samples, p, epochs)
        assert total == 4 * epochs
        want = [p.lr * (1 + math.cos(math.pi * 4 * (e + 1) / total)) / 2 for e in range(epochs)]
        assert lrs == pytest.approx(want, abs=1e-12) and lrs[-1] == pytest.approx(0.0, abs=1e-12)
    flat = train(data, TrainParams(**{**p.__dict__, "lr_schedule": "constant"}), tmp_path / "flat")
    assert all(h["lr"] == p.lr for h in flat.history)


def test_the_average_changes_what_is_validated_and_saved_not_the_optimisation(data, tmp_path):
    p = TrainParams(epochs_history=2, epochs_command=3, max_batches_per_epoch=6, **FAST)
    plain = train(data, p, tmp_path / "plain")
    avg = train(data, TrainParams(**{**p.__dict__, "ema_decay": 0.95}), tmp_path / "ema")
    # the optimiser saw the same weights: stage 1's training losses agree bit for bit (stage 2 then starts from
    # stage 1's average, a different frozen history encoder)
    assert ([h["train_loss"] for h in plain.history if h["stage"] == "history"]
            == [h["train_loss"] for h in avg.history if h["stage"] == "history"])
    # validation is the average's, and so is the checkpoint
    assert [h["val_loss"] for h in plain.history] != [h["val_loss"] for h in avg.history]
    a, b = (read_checkpoint(r.checkpoints["command"])["state_dict"] for r in (plain, avg))
    assert not all(torch.equal(a[k], b[k]) for k in a if k.startswith("command."))
    assert avg.best_val_loss["command"] == min(h["val_loss"] for h in avg.history if h["stage"] == "command")


def test_bad_recipe_values_name_the_key():
    with pytest.raises(ConfigError, match="train.lr_schedule must be one of"):
        TrainParams(lr_schedule="linear")
    with pytest.raises(ConfigError, match=r"train.ema_decay must be in \[0, 1\)"):
        TrainParams(ema_decay=1.0)
