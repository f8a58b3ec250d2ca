"""The policy's parameters: `SVNetArch` and `SVNetParams` (the network), `TrainParams` (config group `train`) and
`RuntimeParams` (`runtime`), apart from the torch modules so that composing the config imports no torch.
`svnet`, `train` and `runtime` import them from here and still export them."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from singer_core.data.schema import SPLIT_LEVELS
from singer_core.errors import ConfigError, SingerError, require
from singer_core.perception.colormap import RunningNormalizer

COMMAND_INPUTS = ("vision", "state")  # what the command head reads besides onboard and z: SVNet / StateSVNet
LR_SCHEDULES = ("constant", "cosine")  # train.lr_schedule

class CheckpointError(SingerError):
    """A checkpoint is missing, malformed, or does not fit the requested architecture or dataset."""


@dataclass(frozen=True)
class SVNetArch:
    """SV-Net's widths and layout, whatever the image size: the `train.*` keys of conf/train, defined here once.

    `TrainParams` inherits these fields (so conf/train stays one flat group) and `SVNetParams` adds the
    image size; neither copies them.

    history_steps: past steps in the history window (15 values each); history_hidden: history MLP widths
    latent_dim: history latent width; vision_input_pool: average-pool factor of the heatmap before the CNN
    vision_stem: stem conv channels; vision_fire: channels of each maxpool + 2 fire stage
    vision_pool: [rows, cols] of the pooled feature grid; vision_hidden: vision MLP widths; vision_dim: its output
    command_hidden: command head widths; dropout: of the vision MLP and command head (0 disables)
    """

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
    dropout: float = 0.1

    def __post_init__(self) -> None:
        for key in ("history_steps", "latent_dim", "vision_input_pool", "vision_stem", "vision_dim"):
            require(getattr(self, key) >= 1, ConfigError, f"train.{key} must be >= 1, got {getattr(self, key)}")
        for key in ("history_hidden", "vision_fire", "vision_hidden", "command_hidden"):
            widths = list(getattr(self, key))
            require(all(int(w) >= 1 for w in widths), ConfigError, f"train.{key} widths must be >= 1, got {widths}")
        require(len(self.vision_fire) >= 1, ConfigError, "train.vision_fire needs at least one fire stage")
        require(len(self.vision_pool) == 2 and min(self.vision_pool) >= 1, ConfigError,
                f"train.vision_pool must be [rows, cols] >= 1, got {list(self.vision_pool)}")
        require(0.0 <= self.dropout < 1.0, ConfigError, f"train.dropout must be in [0, 1), got {self.dropout}")

    def arch_dict(self) -> dict[str, Any]:
        """Only the `SVNetArch` fields (a subclass's own fields left out), as plain JSON types."""
        return json.loads(json.dumps({f.name: getattr(self, f.name) for f in fields(SVNetArch)}))


@dataclass(frozen=True)
class SVNetParams(SVNetArch):
    """Architecture of SV-Net (everything a checkpoint must agree on, plus dropout): `SVNetArch` + image size."""

    image_height: int = 72
    image_width: int = 128
    command_input: str = "vision"

    def __post_init__(self) -> None:
        for key in ("image_height", "image_width"):
            require(getattr(self, key) >= 1, ConfigError, f"dataset.{key} must be >= 1, got {getattr(self, key)}")
        require(self.command_input in COMMAND_INPUTS, ConfigError,
                f"command_input must be one of {list(COMMAND_INPUTS)}, got {self.command_input!r}")
        super().__post_init__()

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(asdict(self)))

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str) -> SVNetParams:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        require(not unknown, CheckpointError, f"{where}: unknown config keys {unknown}; it was written by other code")
        return cls(**d)




@dataclass(frozen=True)
class TrainParams(SVNetArch):
    """Training of SV-Net (config group `train`): the network's fields (`SVNetArch`, history_steps ..
    dropout, documented there) plus these.

    epochs_history / epochs_command: epochs of stage 1 (θ regression) / stage 2 (commands)
    batch_size: samples per optimiser step; lr: Adam learning rate; weight_decay: Adam L2 weight decay
    val_fraction: share of trajectories held out for validation (0: pick checkpoints by training loss)
    split_level: what one trajectory is for the split ("rollout" or the stricter "branch", ...)
    seed: torch/numpy seed (init, shuffling, dropout, split)
    max_batches_per_epoch: cap on optimiser steps per epoch (smoke runs); null = whole epoch
    cpu_threads: torch intra-op threads while training (null: torch's default); 1 avoids thread thrash on
        small shared CPUs
    channels_last: run the vision CNN in channels-last memory format (same outputs; faster on CPU)
    data_on_device: on CUDA, keep the item tables on the GPU (else in pinned host memory, batches copied
        asynchronously); ignored on CPU
    aux_goal_weight: weight of stage 2's auxiliary loss (0: off): a linear probe on the vision feature regresses
        the target's body-frame position (normalised), so the feature has to say where the object is. The probe
        exists only while training; the policy, its checkpoint and its ONNX graph are the same network
    lr_schedule: "constant" (Adam at `lr` throughout) or "cosine" (each stage decays its rate from `lr` to 0 over its
        optimiser steps, torch's CosineAnnealingLR; a DAgger round's warm stage starts again from `lr`)
    ema_decay: 0 = off; else the checkpoint holds an exponential moving average of the trained weights (decay per
        optimiser step, warmed up as min(decay, (1 + t) / (10 + t)): the average spans about the last tenth of the
        steps until the decay is reached, so the initial weights never linger):
        validation, the best-epoch choice and the saved weights are the average's. Why: the last iterate of a
        noisy Adam run is one draw around the optimum, and closed-loop flight is sensitive to that draw
    """

    epochs_history: int = 30
    epochs_command: int = 30
    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 0.0
    val_fraction: float = 0.2
    split_level: str = "rollout"
    seed: int = 0
    max_batches_per_epoch: int | None = None
    cpu_threads: int | None = None
    channels_last: bool = True
    data_on_device: bool = True
    aux_goal_weight: float = 0.0
    lr_schedule: str = "constant"
    ema_decay: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        require(self.aux_goal_weight >= 0 and math.isfinite(self.aux_goal_weight), ConfigError,
                f"train.aux_goal_weight must be >= 0, got {self.aux_goal_weight}")
        require(self.lr_schedule in LR_SCHEDULES, ConfigError,
                f"train.lr_schedule must be one of {list(LR_SCHEDULES)}, got {self.lr_schedule!r}")
        require(0.0 <= self.ema_decay < 1.0, ConfigError,
                f"train.ema_decay must be in [0, 1) (0 = off), got {self.ema_decay}")
        for key in ("epochs_history", "epochs_command"):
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

    def model_config(self, image_height: int, image_width: int) -> SVNetParams:
        """The architecture these params ask for on images of the given size."""
        return SVNetParams(image_height=image_height, image_width=image_width, **self.arch_dict())




@dataclass(frozen=True)
class RuntimeParams:
    """On-board loop rates (config group `runtime`).

    control_hz: policy rate (Hz), must match the training data's rate
    perception_hz: rate of perception updates (Hz); <= control_hz
    normalizer_mode: RunningNormalizer mode ("max": the paper's "highest seen so far in the flight")
    initial_command: [4] command assumed before the first step; null = the policy's training mean
    """

    control_hz: float = 20.0
    perception_hz: float = 12.0
    normalizer_mode: str = "max"
    initial_command: list[float] | None = None

    def __post_init__(self) -> None:
        require(self.control_hz > 0 and math.isfinite(self.control_hz), ConfigError,
                f"runtime.control_hz must be > 0, got {self.control_hz}")
        require(0 < self.perception_hz <= self.control_hz, ConfigError,
                f"runtime.perception_hz must be in (0, control_hz={self.control_hz}], got {self.perception_hz}")
        require(self.initial_command is None or len(self.initial_command) == 4, ConfigError,
                f"runtime.initial_command must be 4 numbers or null, got {self.initial_command}")
        RunningNormalizer(self.normalizer_mode)


