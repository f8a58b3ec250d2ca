"""Two-stage imitation learning of SV-Net, written once top to bottom (CleanRL style).

Stage 1 ("history"): the history encoder + θ head regress the randomised dynamics θ = (m, k_th)
from the sliding window of state changes (MSE in normalised units).
Stage 2 ("command"): the history encoder is frozen; vision encoder + command head regress the
expert's commands (MSE in normalised units). Given the targets' centroids (`goals`), stage 2 trains the
state variant instead (`StateSVNet`: the body-frame goal in place of the vision feature, no images read).
With `train.aux_goal_weight` > 0 (and the centroids as `probe_goals`), a linear probe on the vision feature
regresses the same body-frame goal beside the commands, a dense signal of where the object is for the CNN;
the probe is dropped after training, so the policy and its checkpoint are the network as without it.
`train.lr_schedule: cosine` decays each stage's Adam rate to 0 over its steps; `train.ema_decay` > 0 validates,
picks and saves an exponential moving average of the trained weights (`WeightAverage`) instead of the last iterate.

Windows are split by trajectory (`split_by_trajectory`), normalisation statistics come from the
training split only, each stage keeps its best-validation checkpoint, and the same seed gives the
same weights on the same machine (CPU). Metrics go to the `on_epoch` callback and the returned
`TrainResult`; logging them (MLflow) is the orchestration layer's job.

Data path: the dataset is read once into item tensors (`batches.ItemTensors`: features built
vectorised, images reduced to input-pooled pixel sums shard by shard); each stage then normalises what
stays fixed during it once (the frozen history latent too, in stage 2) into `StageTables`, and a step
is two `index_select`s plus the network, channels-last. On CUDA the tables live on the GPU
(`train.data_on_device`) or in pinned host memory, whole batches copied asynchronously.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from singer_core.data import SingerDataset, WindowDataset, split_by_trajectory
from singer_core.errors import ConfigError, require
from singer_core.policy.batches import ItemTensors, StageTables, epoch_batches
from singer_core.policy.features import ONBOARD_DIM, history_delta_steps, history_dim
from singer_core.policy.params import TrainParams  # noqa: F401 - its old home, still imported
from singer_core.policy.state_input import GOAL_DIM
from singer_core.policy.svnet import (
    ACTION_DIM,
    STD_FLOOR,
    CheckpointError,
    StateSVNet,
    SVNet,
    load_checkpoint,
    save_checkpoint,
    seed_modules,
)
from singer_core.threads import torch_threads

STAGES = ("history", "command")
LATENT_CHUNK = 8192  # items per no-grad pass when a stage's tables are built: bounds memory, not a tunable
EpochCallback = Callable[[str, int, dict[str, float]], None]


class GoalProbe(nn.Module):
    """Training-only head: vision feature [B, vision_dim] -> the body-frame goal [B, 3] in normalised units.

    mean/std: the goal's training-split statistics (m), kept to report the probe's error in metres."""

    def __init__(self, width: int, mean: torch.Tensor, std: torch.Tensor) -> None:
        super().__init__()
        self.linear = nn.Linear(width, GOAL_DIM)
        self.register_buffer("mean", mean.float())
        self.register_buffer("std", std.float().clamp_min(STD_FLOOR))

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        return self.linear(f)


@dataclass
class TrainResult:
    """What training produced, per stage ("history", "command").

    best_val_loss: lowest validation loss (normalised MSE; the training loss when val_fraction is 0;
        inf for a stage run with 0 epochs); checkpoints: stage -> path of its best checkpoint;
    history: one dict per epoch {stage, epoch, train_loss, samples_per_s, samples_per_cpu_s, val_loss,
        val_rmse_<dim>}; samples_per_cpu_s divides by the process's CPU time (all threads) instead of the wall
        clock: with one thread on a shared machine it stays near an idle machine's samples_per_s;
    samples_per_s: training throughput (optimiser steps only, no validation); config: SVNetParams dict;
    split_digest: identifies the train/val split (stage 2 refuses a stage-1 checkpoint of another split)
    prepare_s: seconds spent once reading the dataset into item tensors (not in samples_per_s)
    """

    best_val_loss: dict[str, float]
    checkpoints: dict[str, str]
    history: list[dict[str, Any]]
    samples_per_s: dict[str, float]
    config: dict[str, Any]
    num_train_samples: int
    num_val_samples: int
    split_digest: str
    prepare_s: float = 0.0


def _split_digest(train_w: np.ndarray, val_w: np.ndarray) -> str:
    h = hashlib.sha256(np.ascontiguousarray(train_w, "<i8").tobytes() + b"|" + np.ascontiguousarray(val_w, "<i8")
                       .tobytes())
    return h.hexdigest()[:16]


def split_items(ds: SingerDataset, params: TrainParams) -> tuple[WindowDataset, np.ndarray, np.ndarray, str]:
    """All anchored items of `ds` (no data read yet) and the item indices of the train / val trajectories.

    returns: (items, train item indices, val item indices, digest of the window split)
    """
    train_w, val_w = split_by_trajectory(ds, params.val_fraction, params.seed, params.split_level)
    items = WindowDataset(ds, None, history_delta_steps(params.history_steps))
    item_window = items.windows[items.anchor_window]
    return (items, np.flatnonzero(np.isin(item_window, train_w)), np.flatnonzero(np.isin(item_window, val_w)),
            _split_digest(train_w, val_w))


@torch.no_grad()
def compute_normalization(t: ItemTensors, idx: np.ndarray) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    """Mean/std (float64 sums) of every model input and target over items `idx` (the train split).

    The image statistics come from `t.image_counts`, the exact pixel histogram of the items `t` counted,
    which must be `idx`; when `t` counted none (statistics from a checkpoint) there is no "image" entry.
    """
    require(len(idx) > 0, CheckpointError, "the training split has no samples; add data or lower train.val_fraction")
    require(len(t.counted) == 0 or np.array_equal(t.counted, idx), ValueError,
            "ItemTensors counted other images than the items asked for")
    ids = torch.as_tensor(np.asarray(idx, dtype=np.int64))
    sums = {}
    for k in ("history", "onboard", "theta", "action", *(("goal",) if t.goal is not None else ())):
        x = getattr(t, k).index_select(0, ids).double()
        sums[k] = (x.sum(0), (x * x).sum(0), len(ids))
    if len(t.counted):
        counts = torch.from_numpy(t.image_counts).double()
        v = torch.arange(256, dtype=torch.float64) / 255.0
        sums["image"] = ((counts * v).sum(1), (counts * v * v).sum(1), counts[0].sum())
    out = {}
    for k, (s1, s2, n) in sums.items():
        mean = s1 / n
        out[k] = (mean.float(), (s2 / n - mean * mean).clamp_min(0).sqrt().float())
    return out


@torch.no_grad()
def stage_tables(model: SVNet, stage: str, t: ItemTensors, device: torch.device, on_device: bool,
                 probe: GoalProbe | None = None) -> StageTables:
    """Per-item inputs of `stage`, normalised once with the model's statistics (fixed while a stage trains).

    history: [normalised history (15K) | normalised θ (2)]; command: [normalised onboard (8) | history
    latent z (frozen in this stage) | normalised action (4)] and the pixel-sum image table; for a StateSVNet
    [normalised onboard (8) | z | normalised goal (3) | normalised action (4)] and no images. With a goal
    `probe` (vision command stage) the goal, normalised with the probe's statistics, follows the action (3).
    """
    dev = next(model.parameters()).device
    if stage == "history":
        vec = torch.cat([model.normalize("history", t.history.to(dev)), model.normalize_target("theta", t.theta.to(dev))],
                        dim=1)
        return StageTables.place(vec.cpu(), None, device, on_device)
    was_training = model.training
    model.eval()
    z = torch.cat([model.latent(t.history[a:a + LATENT_CHUNK].to(dev)).cpu() for a in range(0, len(t), LATENT_CHUNK)])
    model.train(was_training)
    state = isinstance(model, StateSVNet)
    goal = [model.normalize("goal", t.goal.to(dev)).cpu()] if state else []
    probed = [((t.goal.to(dev) - probe.mean) / probe.std).cpu()] if probe is not None and not state else []
    vec = torch.cat([model.normalize("onboard", t.onboard.to(dev)).cpu(), z, *goal,
                     model.normalize_target("action", t.action.to(dev)).cpu(), *probed], dim=1)
    return StageTables.place(vec, None if state else t.image, device, on_device)


def step_outputs(model: SVNet, stage: str, tables: StageTables, idx: torch.Tensor,
                 channels_last: bool = True, probe: GoalProbe | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(prediction, target) [B, D] in normalised units for items `idx`: `SVNet.forward`'s layers after the
    normalisation `stage_tables` did once (test_batches checks it equals the model on raw inputs). With a goal
    `probe` (tables built with it) the command's 4 columns are followed by the probe's goal (3)."""
    vec, image = tables.gather(idx)
    if stage == "history":
        k = history_dim(model.cfg.history_steps)
        return model.theta_head(model.history(vec[:, :k])), vec[:, k:]
    lat = model.cfg.latent_dim
    if isinstance(model, StateSVNet):
        cut = ONBOARD_DIM + lat + GOAL_DIM
        return model.command_from_normalized(vec[:, :ONBOARD_DIM], vec[:, ONBOARD_DIM:ONBOARD_DIM + lat],
                                             vec[:, ONBOARD_DIM + lat:cut]), vec[:, cut:]
    img = model.image_from_pixel_sums(image)
    pred, f = model.command_and_feature(vec[:, :ONBOARD_DIM], vec[:, ONBOARD_DIM:ONBOARD_DIM + lat],
                                        img if channels_last else img.contiguous())
    if probe is not None:
        pred = torch.cat([pred, probe(f)], dim=1)
    return pred, vec[:, ONBOARD_DIM + lat:]


def step_loss(pred: torch.Tensor, target: torch.Tensor, probe_weight: float) -> torch.Tensor:
    """MSE of the targets in normalised units; with the probe's columns (after the 4 command ones) the
    command MSE plus probe_weight x the goal MSE."""
    if pred.shape[1] <= ACTION_DIM or probe_weight == 0:
        return ((pred - target) ** 2).mean()
    err = (pred - target) ** 2
    return err[:, :ACTION_DIM].mean() + probe_weight * err[:, ACTION_DIM:].mean()


@torch.no_grad()
def evaluate(model: SVNet, stage: str, tables: StageTables, idx: np.ndarray, batch: int,
             channels_last: bool = True, probe: GoalProbe | None = None) -> dict[str, float]:
    """Mean normalised MSE and per-dim RMSE in physical units over items `idx` (of the commands alone when a goal
    probe runs; its own error is `probe_loss` and `probe_rmse_m`, the RMS distance of its goal from the true one)."""
    model.eval()
    total, count = None, 0
    for b in epoch_batches(idx, batch, None, tables.device, on_host=tables.pinned):
        pred, target = step_outputs(model, stage, tables, b, channels_last, probe)
        se = ((pred - target) ** 2).sum(0)
        total, count = (se if total is None else total + se), count + len(b)
    if total is None:
        return {}
    mse = total / count
    name = "theta" if stage == "history" else "action"
    std = getattr(model, f"{name}_std")
    cols = ("mass", "k_th") if name == "theta" else ("thrust", "wx", "wy", "wz")
    if probe is not None:
        mse, probe_mse = mse[:ACTION_DIM], mse[ACTION_DIM:]
    out = {"loss": float(mse.mean())}
    if probe is not None:
        out.update(probe_loss=float(probe_mse.mean()), probe_rmse_m=float((probe_mse * probe.std ** 2).sum().sqrt()))
    out.update({f"rmse_{c}": float(v) for c, v in zip(cols, (mse.sqrt() * std).tolist())})
    return out


class WeightAverage:
    """Exponential moving average of a stage's trained parameters (train.ema_decay, as diffusion_policy keeps one).

    update() after each optimiser step: shadow <- d * shadow + (1 - d) * weights, d = min(decay, (1 + t) / (10 + t))
    at step t: the average spans roughly the last tenth of the steps taken (never their random start) until d reaches
    `decay`, after ~10 / (1 - decay) steps (0.999: ~9,000, more than a standard-preset stage takes).
    applied() swaps the average into the model for validation and saving, and the live weights back after.
    """

    def __init__(self, params: Sequence[nn.Parameter], decay: float) -> None:
        self.params, self.decay, self.steps = list(params), float(decay), 0
        self.shadow = [p.detach().clone() for p in self.params]

    @torch.no_grad()
    def update(self) -> None:
        self.steps += 1
        weight = 1.0 - min(self.decay, (1.0 + self.steps) / (10.0 + self.steps))
        for s, p in zip(self.shadow, self.params):
            s.lerp_(p, weight)

    @contextlib.contextmanager
    def applied(self) -> Iterator[None]:
        with torch.no_grad():
            live = [p.detach().clone() for p in self.params]
            for p, s in zip(self.params, self.shadow):
                p.copy_(s)
        try:
            yield
        finally:
            with torch.no_grad():
                for p, v in zip(self.params, live):
                    p.copy_(v)


def stage_steps(n_train: int, params: TrainParams, epochs: int) -> int:
    """Optimiser steps a stage takes: full shuffled batches (the ragged last one dropped) per epoch, capped by
    train.max_batches_per_epoch; what the cosine schedule decays over."""
    per_epoch = n_train // params.batch_size if n_train >= params.batch_size else (1 if n_train else 0)
    if params.max_batches_per_epoch is not None:
        per_epoch = min(per_epoch, params.max_batches_per_epoch)
    return epochs * per_epoch


def train(
    dataset: str | os.PathLike[str] | SingerDataset,
    params: TrainParams,
    out_dir: str | os.PathLike[str],
    device: str = "cpu",
    on_epoch: EpochCallback | None = None,
    stages: tuple[str, ...] = STAGES,
    history_checkpoint: str | os.PathLike[str] | None = None,
    goals: Mapping[tuple[str, str], Sequence[float]] | None = None,
    init_checkpoint: str | os.PathLike[str] | None = None,
    probe_goals: Mapping[tuple[str, str], Sequence[float]] | None = None,
) -> TrainResult:
    """Train SV-Net on `dataset`; checkpoints go to `out_dir/{history,command}.pt`.

    device: "cpu" (bit-reproducible for a seed) or "cuda[:i]"
    stages: ("history", "command") both; ("history",) stage 1 only; ("command",) stage 2 from
        `history_checkpoint` (a stage-1 checkpoint of the same architecture, dataset split and image size)
    on_epoch(stage, epoch, metrics): called after every epoch with train/val losses and samples/s
    goals: (scene name, query) -> centroid [3] world m of every target in the dataset: train the state variant
        (`StateSVNet`, the `policy_state` rung) on the same data, its goal input built from the true states
    init_checkpoint: warm start (DAgger's next round): every weight and the normalisation statistics from this
        checkpoint of the same architecture and image size, trained on other data (no split check); the
        statistics stay, so the weights keep meaning what they meant. Ignored when stage 2 runs from
        `history_checkpoint` alone.
    probe_goals: the same centroids for the vision policy's goal probe (`train.aux_goal_weight` > 0); needed then
    """
    with torch_threads(params.cpu_threads):
        return _train(dataset, params, out_dir, device, on_epoch, stages, history_checkpoint, goals, init_checkpoint,
                      probe_goals)


def _train(
    dataset: str | os.PathLike[str] | SingerDataset,
    params: TrainParams,
    out_dir: str | os.PathLike[str],
    device: str,
    on_epoch: EpochCallback | None,
    stages: tuple[str, ...],
    history_checkpoint: str | os.PathLike[str] | None,
    goals: Mapping[tuple[str, str], Sequence[float]] | None = None,
    init_checkpoint: str | os.PathLike[str] | None = None,
    probe_goals: Mapping[tuple[str, str], Sequence[float]] | None = None,
) -> TrainResult:
    """The training loop proper (`train` only pins the CPU thread count around it)."""
    require(bool(stages) and all(s in STAGES for s in stages) and list(stages) == sorted(stages, key=STAGES.index),
            ConfigError, f"stages must be an ordered subset of {list(STAGES)}, got {list(stages)}")
    require("history" in stages or history_checkpoint is not None or init_checkpoint is not None, ConfigError,
            "training the command stage alone needs history_checkpoint (a stage-1 checkpoint) or init_checkpoint")
    dev = torch.device(device)
    require(dev.type != "cuda" or torch.cuda.is_available(), ConfigError,
            f"device={device!r} but CUDA is not available; use device=cpu")
    out = Path(out_dir)
    ds = dataset if isinstance(dataset, SingerDataset) else SingerDataset.open(dataset)
    cfg = params.model_config(ds.params.image_height, ds.params.image_width)
    # Every draw comes from generators of this call: the process's global ones are shared with the stages that
    # run beside training, and their draws would make one seed give different models (the fault test's twin runs).
    init = torch.Generator().manual_seed(params.seed)

    # -- data: every item read once into tensors, items split by trajectory ----------------------
    t_prep = time.perf_counter()
    items, train_idx, val_idx, digest = split_items(ds, params)
    require(len(train_idx) > 0, CheckpointError, f"{ds.path}: no training samples after the split; add data")
    probing = params.aux_goal_weight > 0 and "command" in stages and goals is None
    require(not probing or probe_goals is not None, ConfigError,
            f"train.aux_goal_weight is {params.aux_goal_weight} but no target centroids were given for the goal "
            f"probe (probe_goals); pass them or set train.aux_goal_weight=0")
    model = None
    if history_checkpoint is not None and "history" not in stages:
        # Before the samples are read: a checkpoint from another split fails in seconds, not after minutes of loading.
        model, info = load_checkpoint(history_checkpoint, expected=cfg)  # checks image size and widths first
        found = info["meta"].get("split_digest")
        require(found == digest, CheckpointError,
                f"history checkpoint {history_checkpoint} was trained on split {found}, this run splits {ds.path} "
                f"into {digest} (train.seed/val_fraction/split_level or the data differ); retrain stage 1")
    # The image histogram feeds only fresh normalisation statistics; a checkpoint brings its own. A warm history
    # stage of zero epochs (a DAgger round's default) then reads no image at all.
    fresh = model is None and init_checkpoint is None
    tensors = ItemTensors.build(ds, params.history_steps, params.vision_input_pool,
                                count=train_idx if fresh else np.zeros(0, np.int64), items=items,
                                images="command" in stages and goals is None,
                                goals=goals if goals is not None else probe_goals if probing else None)

    # -- model: fresh with training-split statistics, or a stage-1 checkpoint ---------------------
    if model is None and init_checkpoint is not None:  # (model: the stage-1 checkpoint loaded above)
        model, _ = load_checkpoint(init_checkpoint, expected=cfg)  # warm start: weights and normalisation kept
    elif model is None:
        model = SVNet(cfg)
        seed_modules(model, init)
        stats = compute_normalization(tensors, train_idx)
        model.set_normalization({k: v for k, v in stats.items() if k in model.normalized})
    if goals is not None:  # the state variant: the same history encoder, the goal in place of the vision feature
        model = StateSVNet.from_history(model)
        seed_modules(model.command, init)  # the fresh head; the history encoder is the checkpoint's
        model.set_normalization({"goal": compute_normalization(tensors, train_idx)["goal"]})
    probe = None
    if probing:
        mean, std = compute_normalization(tensors, train_idx)["goal"]
        probe = GoalProbe(model.cfg.vision_dim, mean, std)
        seed_modules(probe, init)
    model.to(dev)
    if probe is not None:
        probe.to(dev)
    if params.channels_last and model.vision is not None:
        model.vision.to(memory_format=torch.channels_last)
    prepare_s = time.perf_counter() - t_prep

    result = TrainResult(best_val_loss={}, checkpoints={}, history=[], samples_per_s={}, config=model.cfg.to_dict(),
                         num_train_samples=len(train_idx), num_val_samples=len(val_idx), split_digest=digest,
                         prepare_s=prepare_s)
    if history_checkpoint is not None and "history" not in stages:
        result.checkpoints["history"] = str(history_checkpoint)

    # -- the stages -------------------------------------------------------------------------------
    for stage in stages:
        heads = [m for m in (model.vision, model.command) if m is not None]  # no vision in the state variant
        frozen = [model.history, model.theta_head] if stage == "command" else heads
        for m in frozen:
            m.requires_grad_(False)
        trained = [model.history, model.theta_head] if stage == "history" else heads
        for m in trained:
            m.requires_grad_(True)
        stage_probe = probe if stage == "command" else None
        weights = [p for m in [*trained, *([stage_probe] if stage_probe else [])] for p in m.parameters()]
        opt = torch.optim.Adam(weights, lr=params.lr, weight_decay=params.weight_decay, fused=True)  # one kernel for all
        epochs = params.epochs_history if stage == "history" else params.epochs_command
        sched = (torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, stage_steps(len(train_idx), params, epochs)))
                 if params.lr_schedule == "cosine" else None)
        ema = WeightAverage(weights, params.ema_decay) if params.ema_decay > 0 else None
        gen = torch.Generator().manual_seed(params.seed * 1000 + STAGES.index(stage))
        masks = torch.Generator(device=dev).manual_seed(params.seed * 1000 + 500 + STAGES.index(stage))
        seed_modules(model, dropout=masks)
        t_prep = time.perf_counter()
        tables = stage_tables(model, stage, tensors, dev, params.data_on_device, stage_probe)
        result.prepare_s += time.perf_counter() - t_prep
        ckpt = out / f"{stage}.pt"
        best, best_state, seen, busy = math.inf, None, 0, 0.0
        for epoch in range(epochs):
            model.train()
            for m in frozen:
                m.eval()
            t0, c0, run_loss, run_n = time.perf_counter(), time.process_time(), torch.zeros((), device=dev), 0
            batches = epoch_batches(train_idx, params.batch_size, gen, dev, on_host=tables.pinned)
            for i, idx in enumerate(batches):
                if params.max_batches_per_epoch is not None and i >= params.max_batches_per_epoch:
                    break
                pred, target = step_outputs(model, stage, tables, idx, params.channels_last, stage_probe)
                loss = step_loss(pred, target, params.aux_goal_weight)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                if sched is not None:
                    sched.step()
                if ema is not None:
                    ema.update()
                run_loss += loss.detach() * len(idx)  # stays on the device: no sync per step
                run_n += len(idx)
            epoch_loss = float(run_loss) / max(run_n, 1)  # syncs a GPU before the clock is read
            dt, cpu = time.perf_counter() - t0, time.process_time() - c0
            seen, busy = seen + run_n, busy + dt
            metrics = {"train_loss": epoch_loss, "samples_per_s": run_n / max(dt, 1e-9),
                       "samples_per_cpu_s": run_n / max(cpu, 1e-9), "lr": opt.param_groups[0]["lr"]}
            with ema.applied() if ema is not None else contextlib.nullcontext():  # validate and keep the average
                val = evaluate(model, stage, tables, val_idx, max(256, params.batch_size), params.channels_last,
                               stage_probe) if len(val_idx) else {}
                metrics.update({f"val_{k}": v for k, v in val.items()})
                score = metrics.get("val_loss", metrics["train_loss"])
                if score < best:
                    best = score
                    best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
                    save_checkpoint(model, ckpt, stage, {"epoch": epoch, "val_loss": score, "split_digest": digest,
                                                         "dataset": str(ds.path), "train_params": asdict(params)})
            result.history.append({"stage": stage, "epoch": epoch, **metrics})
            if on_epoch is not None:
                on_epoch(stage, epoch, metrics)
        if best_state is None:  # zero epochs: keep the (untrained) weights so the next stage has a file
            save_checkpoint(model, ckpt, stage, {"epoch": -1, "val_loss": None, "split_digest": digest,
                                                 "dataset": str(ds.path), "train_params": asdict(params)})
        else:
            model.load_state_dict(best_state)  # the next stage starts from the best weights of this one
        result.best_val_loss[stage] = best
        result.checkpoints[stage] = str(ckpt)
        result.samples_per_s[stage] = seen / busy if busy > 0 else 0.0
    return result

