"""Two-stage imitation learning of SV-Net, written once top to bottom (CleanRL style).

Stage 1 ("history"): the history encoder + θ head regress the randomised dynamics θ = (m, k_th)
from the sliding window of state changes (MSE in normalised units).
Stage 2 ("command"): the history encoder is frozen; vision encoder + command head regress the
expert's commands (MSE in normalised units).

Windows are split by trajectory (`split_by_trajectory`), normalisation statistics come from the
training split only, each stage keeps its best-validation checkpoint, and the same seed gives the
same weights on the same machine (CPU). Metrics go to the `on_epoch` callback and the returned
`TrainResult`; logging them (MLflow) is the orchestration layer's job.
"""

from __future__ import annotations

import hashlib
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import BatchSampler, DataLoader, SubsetRandomSampler

from singer_core.data import SingerDataset, split_by_trajectory
from singer_core.data.reader import SPLIT_LEVELS
from singer_core.errors import ConfigError, require
from singer_core.policy.features import WindowBatches
from singer_core.policy.svnet import CheckpointError, SVNet, SVNetConfig, load_checkpoint, save_checkpoint
from singer_core.threads import torch_threads

STAGES = ("history", "command")
EpochCallback = Callable[[str, int, dict[str, float]], None]


@dataclass(frozen=True)
class TrainParams:
    """Training of SV-Net (config group `train`).

    epochs_history / epochs_command: epochs of stage 1 (θ regression) / stage 2 (commands)
    batch_size: samples per optimiser step; lr: Adam learning rate; weight_decay: Adam L2 weight decay
    dropout: dropout of the vision MLP and command head (0 disables)
    val_fraction: share of trajectories held out for validation (0: pick checkpoints by training loss)
    split_level: what one trajectory is for the split ("rollout" or the stricter "branch", ...)
    seed: torch/numpy seed (init, shuffling, dropout, split)
    num_workers: DataLoader worker processes (0 = in the training process)
    max_batches_per_epoch: cap on optimiser steps per epoch (smoke runs); null = whole epoch
    cpu_threads: torch intra-op threads while training (null: torch's default); 1 avoids thread thrash on
        small shared CPUs
    history_steps .. command_hidden: SV-Net widths (see svnet.SVNetConfig)
    """

    epochs_history: int = 30
    epochs_command: int = 30
    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 0.0
    dropout: float = 0.1
    val_fraction: float = 0.2
    split_level: str = "rollout"
    seed: int = 0
    num_workers: int = 0
    max_batches_per_epoch: int | None = None
    cpu_threads: int | None = None
    history_steps: int = 5
    history_hidden: list[int] = field(default_factory=lambda: [64, 32])
    latent_dim: int = 8
    vision_input_pool: int = 1
    vision_stem: int = 16
    vision_fire: list[int] = field(default_factory=lambda: [32, 64])
    vision_pool: list[int] = field(default_factory=lambda: [3, 4])
    vision_hidden: list[int] = field(default_factory=lambda: [512, 256])
    vision_dim: int = 128
    command_hidden: list[int] = field(default_factory=lambda: [100, 100])

    def __post_init__(self) -> None:
        for key in ("epochs_history", "epochs_command", "num_workers"):
            require(getattr(self, key) >= 0, ConfigError, f"train.{key} must be >= 0, got {getattr(self, key)}")
        require(self.batch_size >= 1, ConfigError, f"train.batch_size must be >= 1, got {self.batch_size}")
        require(self.lr > 0 and math.isfinite(self.lr), ConfigError, f"train.lr must be > 0, got {self.lr}")
        require(self.weight_decay >= 0, ConfigError, f"train.weight_decay must be >= 0, got {self.weight_decay}")
        require(0.0 <= self.val_fraction < 1.0, ConfigError, f"train.val_fraction must be in [0, 1), got "
                f"{self.val_fraction}")
        require(self.split_level in SPLIT_LEVELS, ConfigError,
                f"train.split_level must be one of {list(SPLIT_LEVELS)}, got {self.split_level!r}")
        require(self.cpu_threads is None or self.cpu_threads >= 1, ConfigError,
                f"train.cpu_threads must be >= 1 or null, got {self.cpu_threads}")
        require(self.max_batches_per_epoch is None or self.max_batches_per_epoch >= 1, ConfigError,
                f"train.max_batches_per_epoch must be >= 1 or null, got {self.max_batches_per_epoch}")
        self.model_config(72, 128)  # validates the widths with train.* key names

    def model_config(self, image_height: int, image_width: int) -> SVNetConfig:
        """The architecture these params ask for on images of the given size."""
        return SVNetConfig(
            image_height=image_height, image_width=image_width, history_steps=self.history_steps,
            history_hidden=list(self.history_hidden), latent_dim=self.latent_dim,
            vision_input_pool=self.vision_input_pool, vision_stem=self.vision_stem,
            vision_fire=list(self.vision_fire), vision_pool=list(self.vision_pool),
            vision_hidden=list(self.vision_hidden), vision_dim=self.vision_dim,
            command_hidden=list(self.command_hidden), dropout=self.dropout,
        )


@dataclass
class TrainResult:
    """What training produced, per stage ("history", "command").

    best_val_loss: lowest validation loss (normalised MSE; the training loss when val_fraction is 0;
        inf for a stage run with 0 epochs); checkpoints: stage -> path of its best checkpoint;
    history: one dict per epoch {stage, epoch, train_loss, samples_per_s, val_loss, val_rmse_<dim>};
    samples_per_s: training throughput (optimiser steps only, no validation); config: SVNetConfig dict;
    split_digest: identifies the train/val split (stage 2 refuses a stage-1 checkpoint of another split)
    """

    best_val_loss: dict[str, float]
    checkpoints: dict[str, str]
    history: list[dict[str, Any]]
    samples_per_s: dict[str, float]
    config: dict[str, Any]
    num_train_samples: int
    num_val_samples: int
    split_digest: str


def _split_digest(train_w: np.ndarray, val_w: np.ndarray) -> str:
    h = hashlib.sha256(np.ascontiguousarray(train_w, "<i8").tobytes() + b"|" + np.ascontiguousarray(val_w, "<i8")
                       .tobytes())
    return h.hexdigest()[:16]


def split_items(ds: SingerDataset, params: TrainParams) -> tuple[WindowBatches, np.ndarray, np.ndarray, str]:
    """All anchored items of `ds` (in memory) and the item indices of the train / val trajectories.

    returns: (items, train item indices, val item indices, digest of the window split)
    """
    train_w, val_w = split_by_trajectory(ds, params.val_fraction, params.seed, params.split_level)
    items = WindowBatches(ds, params.history_steps)
    item_window = items.items.windows[items.items.anchor_window]
    return (items, np.flatnonzero(np.isin(item_window, train_w)), np.flatnonzero(np.isin(item_window, val_w)),
            _split_digest(train_w, val_w))


def _loader(items: WindowBatches, idx: np.ndarray, batch: int, params: TrainParams, device: torch.device,
            gen: torch.Generator | None = None) -> DataLoader:
    """Batches of items `idx`: shuffled with `gen` (dropping a ragged last batch), else in order."""
    order = SubsetRandomSampler(idx.tolist(), generator=gen) if gen is not None else idx.tolist()
    sampler = BatchSampler(order, batch, drop_last=gen is not None and len(idx) >= batch)
    return DataLoader(items, sampler=sampler, batch_size=None, num_workers=params.num_workers,
                      pin_memory=device.type == "cuda", persistent_workers=params.num_workers > 0 and gen is not None)

@torch.no_grad()
def compute_normalization(loader: DataLoader) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    """Mean/std (float64 sums) of every model input and target over one pass of `loader` (the train split)."""
    sums: dict[str, list[torch.Tensor]] = {}
    n: dict[str, int] = {}
    for b in loader:
        cols = {"history": b["history"].double(), "onboard": b["onboard"].double(), "theta": b["theta"].double(),
                "action": b["action"].double(),
                "image": (b["image"].double() / 255.0).permute(0, 2, 3, 1).reshape(-1, 3)}
        for k, x in cols.items():
            s = sums.setdefault(k, [torch.zeros(x.shape[1], dtype=torch.float64)] * 2)
            sums[k] = [s[0] + x.sum(0), s[1] + (x * x).sum(0)]
            n[k] = n.get(k, 0) + x.shape[0]
    require(bool(n), CheckpointError, "the training split has no samples; add data or lower train.val_fraction")
    out = {}
    for k, (s1, s2) in sums.items():
        mean = s1 / n[k]
        out[k] = (mean.float(), (s2 / n[k] - mean * mean).clamp_min(0).sqrt().float())
    return out


def _loss_terms(model: SVNet, stage: str, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, str]:
    """Per-sample, per-dim squared error in normalised units [B, D] and the target's name."""
    if stage == "history":
        return (model.theta_normalized(b["history"]) - model.normalize_target("theta", b["theta"])) ** 2, "theta"
    pred = model.command_normalized(b["history"], b["image"], b["onboard"])
    return (pred - model.normalize_target("action", b["action"])) ** 2, "action"


@torch.no_grad()
def evaluate(model: SVNet, stage: str, loader: DataLoader, device: torch.device) -> dict[str, float]:
    """Mean normalised MSE and per-dim RMSE in physical units over `loader`."""
    model.eval()
    total, count, name = None, 0, "theta"
    for b in loader:
        b = {k: v.to(device) for k, v in b.items()}
        se, name = _loss_terms(model, stage, b)
        total = se.sum(0) if total is None else total + se.sum(0)
        count += se.shape[0]
    if total is None:
        return {}
    mse = total / count
    std = getattr(model, f"{name}_std")
    cols = ("mass", "k_th") if name == "theta" else ("thrust", "wx", "wy", "wz")
    out = {"loss": float(mse.mean())}
    out.update({f"rmse_{c}": float(v) for c, v in zip(cols, (mse.sqrt() * std).tolist())})
    return out


def train(
    dataset: str | os.PathLike[str] | SingerDataset,
    params: TrainParams,
    out_dir: str | os.PathLike[str],
    device: str = "cpu",
    on_epoch: EpochCallback | None = None,
    stages: tuple[str, ...] = STAGES,
    history_checkpoint: str | os.PathLike[str] | None = None,
) -> TrainResult:
    """Train SV-Net on `dataset`; checkpoints go to `out_dir/{history,command}.pt`.

    device: "cpu" (bit-reproducible for a seed) or "cuda[:i]"
    stages: ("history", "command") both; ("history",) stage 1 only; ("command",) stage 2 from
        `history_checkpoint` (a stage-1 checkpoint of the same architecture, dataset split and image size)
    on_epoch(stage, epoch, metrics): called after every epoch with train/val losses and samples/s
    """
    with torch_threads(params.cpu_threads):
        return _train(dataset, params, out_dir, device, on_epoch, stages, history_checkpoint)


def _train(
    dataset: str | os.PathLike[str] | SingerDataset,
    params: TrainParams,
    out_dir: str | os.PathLike[str],
    device: str,
    on_epoch: EpochCallback | None,
    stages: tuple[str, ...],
    history_checkpoint: str | os.PathLike[str] | None,
) -> TrainResult:
    """The training loop proper (`train` only pins the CPU thread count around it)."""
    require(bool(stages) and all(s in STAGES for s in stages) and list(stages) == sorted(stages, key=STAGES.index),
            ConfigError, f"stages must be an ordered subset of {list(STAGES)}, got {list(stages)}")
    require("history" in stages or history_checkpoint is not None, ConfigError,
            "training the command stage alone needs history_checkpoint (a stage-1 checkpoint)")
    dev = torch.device(device)
    require(dev.type != "cuda" or torch.cuda.is_available(), ConfigError,
            f"device={device!r} but CUDA is not available; use device=cpu")
    out = Path(out_dir)
    ds = dataset if isinstance(dataset, SingerDataset) else SingerDataset.open(dataset)
    cfg = params.model_config(ds.params.image_height, ds.params.image_width)
    torch.manual_seed(params.seed)
    np.random.seed(params.seed % 2**32)

    # -- data: one in-memory view of all windows, items split by trajectory ----------------------
    items, train_idx, val_idx, digest = split_items(ds, params)
    require(len(train_idx) > 0, CheckpointError, f"{ds.path}: no training samples after the split; add data")
    val_loader = _loader(items, val_idx, max(256, params.batch_size), params, dev) if len(val_idx) else None

    # -- model: fresh with training-split statistics, or a stage-1 checkpoint ---------------------
    if history_checkpoint is not None and "history" not in stages:
        model, info = load_checkpoint(history_checkpoint, expected=cfg)  # checks image size and widths first
        found = info["meta"].get("split_digest")
        require(found == digest, CheckpointError,
                f"history checkpoint {history_checkpoint} was trained on split {found}, this run splits {ds.path} "
                f"into {digest} (train.seed/val_fraction/split_level or the data differ); retrain stage 1")
    else:
        model = SVNet(cfg)
        model.set_normalization(compute_normalization(_loader(items, train_idx, 1024, params, dev)))
    model.to(dev)

    result = TrainResult(best_val_loss={}, checkpoints={}, history=[], samples_per_s={}, config=cfg.to_dict(),
                         num_train_samples=len(train_idx), num_val_samples=len(val_idx), split_digest=digest)
    if history_checkpoint is not None and "history" not in stages:
        result.checkpoints["history"] = str(history_checkpoint)

    # -- the stages -------------------------------------------------------------------------------
    for stage in stages:
        frozen = [model.history, model.theta_head] if stage == "command" else [model.vision, model.command]
        for m in frozen:
            m.requires_grad_(False)
        trained = [model.history, model.theta_head] if stage == "history" else [model.vision, model.command]
        for m in trained:
            m.requires_grad_(True)
        opt = torch.optim.Adam([p for m in trained for p in m.parameters()], lr=params.lr,
                               weight_decay=params.weight_decay)
        gen = torch.Generator().manual_seed(params.seed * 1000 + STAGES.index(stage))
        train_loader = _loader(items, train_idx, params.batch_size, params, dev, gen)
        epochs = params.epochs_history if stage == "history" else params.epochs_command
        ckpt = out / f"{stage}.pt"
        best, best_state, seen, busy = math.inf, None, 0, 0.0
        for epoch in range(epochs):
            model.train()
            for m in frozen:
                m.eval()
            t0, run_loss, run_n = time.perf_counter(), torch.zeros((), device=dev), 0
            for i, b in enumerate(train_loader):
                if params.max_batches_per_epoch is not None and i >= params.max_batches_per_epoch:
                    break
                b = {k: v.to(dev, non_blocking=True) for k, v in b.items()}
                loss = _loss_terms(model, stage, b)[0].mean()
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                run_loss += loss.detach() * len(b["history"])  # stays on the device: no sync per step
                run_n += len(b["history"])
            epoch_loss = float(run_loss) / max(run_n, 1)  # syncs a GPU before the clock is read
            dt = time.perf_counter() - t0
            seen, busy = seen + run_n, busy + dt
            metrics = {"train_loss": epoch_loss, "samples_per_s": run_n / max(dt, 1e-9)}
            val = evaluate(model, stage, val_loader, dev) if val_loader is not None else {}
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

