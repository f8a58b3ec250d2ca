"""The vision policy's goal probe (`train.aux_goal_weight`): a training-only linear head on the vision feature that
regresses the target's body-frame position beside the commands. It must learn, leave the policy's checkpoint the
network it was, change nothing when its weight is 0, refuse to run without centroids, and keep every stage key
that it does not change."""

from __future__ import annotations

import pytest
import torch

from flows.config import load_config
from flows.plan import make_plan
from singer_core.errors import ConfigError
from singer_core.policy import SVNetParams, TrainParams, load_checkpoint, read_checkpoint, train
from singer_core.policy.svnet import SVNet
from tests.policy.test_train import FAST, make_dataset

pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py
# Far away, so that the body-frame goal is a function of the attitude, which the vision encoder reads beside the
# image: learnable on the synthetic data, whose heatmap blob is not at any fixed point.
GOALS = {("office", "red ball"): [400.0, 300.0, -1.0]}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Stage 1 once; stage 2 without a probe, with one of weight 0, and with one of weight 1, from that checkpoint."""
    root = tmp_path_factory.mktemp("probe")
    data = make_dataset(root, n_rollouts=32)
    base = TrainParams(epochs_history=2, epochs_command=5, **FAST)
    stage1 = train(data, base, root / "s1", stages=("history",))
    h = stage1.checkpoints["history"]
    out = {"plain": train(data, base, root / "plain", stages=("command",), history_checkpoint=h)}
    out["zero"] = train(data, base, root / "zero", stages=("command",), history_checkpoint=h, probe_goals=GOALS)
    probed = TrainParams(epochs_history=2, epochs_command=5, aux_goal_weight=1.0, **FAST)
    out["probe"] = train(data, probed, root / "probe", stages=("command",), history_checkpoint=h, probe_goals=GOALS)
    return data, h, out


def test_the_probe_learns_where_the_goal_is_and_is_reported_in_metres(runs):
    _, _, out = runs
    hist = out["probe"].history
    rmse = [e["val_probe_rmse_m"] for e in hist]
    assert all(e["val_probe_loss"] >= 0 for e in hist)
    assert rmse[-1] < 0.8 * rmse[0], rmse  # the feature carries the goal, more so as it trains
    assert "val_probe_rmse_m" not in out["plain"].history[0]
    # the command loss is still what the checkpoint is chosen by: the same column set as without the probe
    assert {k for k in hist[0] if k.startswith("val_rmse_")} == {k for k in out["plain"].history[0]
                                                                 if k.startswith("val_rmse_")}


def test_the_probe_leaves_no_trace_in_the_policy(runs):
    _, _, out = runs
    plain = read_checkpoint(out["plain"].checkpoints["command"])["state_dict"]
    probed = read_checkpoint(out["probe"].checkpoints["command"])["state_dict"]
    assert set(plain) == set(probed) and not any("probe" in k for k in probed)
    model, info = load_checkpoint(out["probe"].checkpoints["command"])
    assert type(model) is SVNet and SVNetParams.from_dict(info["config"], "probe") == \
        SVNetParams.from_dict(read_checkpoint(out["plain"].checkpoints["command"])["config"], "plain")
    # it did train the vision encoder differently
    assert not torch.equal(plain["vision.mlp.0.weight"], probed["vision.mlp.0.weight"])


def test_weight_zero_is_training_without_a_probe_bit_for_bit(runs):
    _, _, out = runs
    a = read_checkpoint(out["plain"].checkpoints["command"])["state_dict"]
    b = read_checkpoint(out["zero"].checkpoints["command"])["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert [e["val_loss"] for e in out["plain"].history] == [e["val_loss"] for e in out["zero"].history]


def test_a_probe_without_centroids_is_refused(runs, tmp_path):
    data, h, _ = runs
    params = TrainParams(epochs_history=0, epochs_command=1, aux_goal_weight=0.5, **FAST)
    with pytest.raises(ConfigError, match="aux_goal_weight is 0.5 but no target centroids"):
        train(data, params, tmp_path, stages=("command",), history_checkpoint=h)
    with pytest.raises(ConfigError, match="aux_goal_weight must be >= 0"):
        TrainParams(aux_goal_weight=-1.0)


QUICK = ["experiment=quick", "paths.artifacts=/nonexistent-probe-plan", "dagger.rounds=1"]  # plans only


def test_only_the_command_stages_read_the_probe_and_get_the_centroids():
    off, on = (make_plan(load_config([*QUICK, f"train.aux_goal_weight={w}"])) for w in (0.0, 1.0))
    assert off.learning[0].key == on.learning[0].key  # the history encoder does not see the probe
    # nor does the state rung on the behaviour-cloning data; after a round it trains on the round's aggregate, whose
    # flights the probed policy flew, so there it moves with the probe
    assert off.state_learning[0].key != on.state_learning[0].key
    bc_off, bc_on = (make_plan(load_config([*QUICK, "dagger.rounds=0", f"train.aux_goal_weight={w}"])) for w in (0, 1))
    assert bc_off.state_learning[0].key == bc_on.state_learning[0].key
    assert off.learning[1].key != on.learning[1].key
    assert not any(r.startswith("centroid") for r in off.learning[1].upstream)
    cents = {f"centroid:{i}": t.centroid.key for i, t in enumerate(on.targets)}
    for command in (on.learning[1], on.dagger[0].learning[1]):
        assert {r: k for r, k in command.upstream.items() if r.startswith("centroid")} == cents
        assert command.inputs["targets"] == [[t.scene_name, t.query] for t in on.targets]
    again = make_plan(load_config([*QUICK, "train.aux_goal_weight=0"]))
    assert {n.key for n in again.nodes()} == {n.key for n in off.nodes()}
