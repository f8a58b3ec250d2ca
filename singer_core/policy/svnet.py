"""SV-Net (SOUS-VIDE / SINGER): history encoder, from-scratch vision encoder and command head.

    history [B, 15K] ─► MLP (64, 32) ─► latent z [B, 8] ─► linear ─► θ̂ = (m, k_th)       (stage 1)
    image [B, 3, H, W] ─► SqueezeNet-like CNN ─┐
    [altitude, q] ─────────────────────────────┴► MLP (512, 256) ─► vision f [B, 128]
    [altitude, v, q] ⊕ z ⊕ f ─► MLP (100, 100) ─► u = [normalized thrust, ω body rad/s]  (stage 2)

`StateSVNet` (command_input "state", the evaluation's `policy_state` rung) is the same network with f
replaced by the goal's true position in the body frame g [B, 3] (`state_input.goal_in_body`): no vision
encoder, the same history encoder and command head, so it separates learning the control from perceiving.

Normalisation statistics of the training split live in buffers, so `forward` (and the exported ONNX
graph) takes raw physical inputs and returns raw commands. Checkpoints are `torch.save` of a dict of
plain types and tensors (state_dict + JSON-able config) that loads with `weights_only=True`.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import torch
from torch import nn

from singer_core.errors import ConfigError, require
from singer_core.policy.features import ONBOARD_DIM, history_dim
from singer_core.policy.params import CheckpointError, SVNetArch, SVNetParams  # noqa: F401 - their old home, still imported
from singer_core.policy.state_input import GOAL_DIM

CHECKPOINT_FORMAT = "singer-svnet"
CHECKPOINT_VERSION = 1
THETA_DIM = 2
ACTION_DIM = 4
STD_FLOOR = 1e-3  # a feature constant over the training set is centred, not blown up


def mlp(sizes: list[int], dropout: float = 0.0, last_act: bool = False) -> nn.Sequential:
    """Linear layers of `sizes` with ReLU (and dropout) between them."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2 or last_act:
            layers.append(nn.ReLU())
            if dropout > 0:
                layers.append(Dropout(dropout))
    return nn.Sequential(*layers)


class Dropout(nn.Module):
    """Inverted dropout that draws its masks from `generator` (the training's own), not torch's process-wide one.

    Training runs beside other stages in one process; anything they draw from the global generator (building a
    network, say) would otherwise shift the masks, and one seed would stop giving one model."""

    def __init__(self, p: float) -> None:
        super().__init__()
        self.p = p
        self.generator: torch.Generator | None = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0:
            return x
        keep = torch.rand(x.shape, generator=self.generator, device=x.device, dtype=x.dtype) >= self.p
        return x * keep / (1.0 - self.p)

    def extra_repr(self) -> str:
        return f"p={self.p}"


def seed_modules(module: nn.Module, init: torch.Generator | None = None, dropout: torch.Generator | None = None) -> None:
    """Give `module` weights drawn from `init` (torch's default schemes for Linear and Conv2d) and/or point its
    dropout layers at `dropout`: a seeded training that reads nothing from torch's global generator."""
    for m in module.modules():
        if init is not None and isinstance(m, nn.Linear | nn.Conv2d):
            nn.init.kaiming_uniform_(m.weight, a=math.sqrt(5), generator=init)  # as reset_parameters does
            if m.bias is not None:
                fan_in, _ = nn.init._calculate_fan_in_and_fan_out(m.weight)
                bound = 1.0 / math.sqrt(fan_in) if fan_in > 0 else 0.0
                nn.init.uniform_(m.bias, -bound, bound, generator=init)
        if dropout is not None and isinstance(m, Dropout):
            m.generator = dropout


class Fire(nn.Module):
    """SqueezeNet fire module: 1x1 squeeze to out/4, then concatenated 1x1 and 3x3 expands (out channels)."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        s = max(cout // 4, 1)
        self.squeeze = nn.Conv2d(cin, s, 1)
        self.expand1 = nn.Conv2d(s, cout // 2, 1)
        self.expand3 = nn.Conv2d(s, cout - cout // 2, 3, padding=1)
        self.act = nn.ReLU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = self.act(self.squeeze(x))
        return self.act(torch.cat([self.expand1(s), self.expand3(s)], dim=1))


class VisionEncoder(nn.Module):
    """Heatmap [B, 3, H, W] (normalised) + [altitude, q] [B, 5] -> features [B, vision_dim].

    Layout: [avg pool vision_input_pool] -> stride-2 stem conv -> per fire stage: maxpool + 2 fire modules.
    """

    def __init__(self, cfg: SVNetParams) -> None:
        super().__init__()
        # Optional average pool of the heatmap first: a smooth blob loses little, the CNN costs pool^2 less.
        pool_in = [nn.AvgPool2d(cfg.vision_input_pool)] if cfg.vision_input_pool > 1 else []
        layers: list[nn.Module] = [*pool_in, nn.Conv2d(3, cfg.vision_stem, 3, stride=2, padding=1), nn.ReLU()]
        c = cfg.vision_stem
        for w in cfg.vision_fire:
            layers += [nn.MaxPool2d(3, stride=2, ceil_mode=True), Fire(c, w), Fire(w, w)]
            c = w
        self.cnn = nn.Sequential(*layers)
        self.input_pooled = cfg.vision_input_pool > 1  # cnn[0] is then the input pool
        with torch.no_grad():
            fh, fw = self.cnn(torch.zeros(1, 3, cfg.image_height, cfg.image_width)).shape[-2:]
        ph, pw = cfg.vision_pool
        require(fh >= ph and fw >= pw, ConfigError,
                f"train.vision_pool {ph}x{pw} exceeds the {fh}x{fw} feature map of {cfg.image_height}x"
                f"{cfg.image_width} images; use a smaller pool or fewer fire stages")
        # Fixed-kernel average pool onto exactly ph x pw cells (ONNX-exportable, unlike a non-dividing adaptive pool).
        sh, sw = fh // ph, fw // pw
        self.pool = nn.AvgPool2d((fh - (ph - 1) * sh, fw - (pw - 1) * sw), stride=(sh, sw))
        self.mlp = mlp([c * ph * pw + 5, *cfg.vision_hidden, cfg.vision_dim], cfg.dropout, last_act=True)

    def forward(self, image: torch.Tensor, alt_att: torch.Tensor) -> torch.Tensor:
        """image: [B, 3, H, W] normalised; alt_att: [B, 5] normalised [altitude, q] -> [B, vision_dim]."""
        return self.encode(self.cnn[0](image) if self.input_pooled else image, alt_att)

    def encode(self, image: torch.Tensor, alt_att: torch.Tensor) -> torch.Tensor:
        """`forward` after the input pool: image [B, 3, H/p, W/p] normalised (p = vision_input_pool).

        Training feeds it pooled images straight from its tables (the pool is linear, so pooling the
        raw pixels once equals pooling the normalised image every step); any memory format works.
        """
        x = self.cnn[1:](image) if self.input_pooled else self.cnn(image)
        x = self.pool(x.contiguous()).flatten(1)  # NCHW for the tiny final pool: its channels-last backward is slow
        return self.mlp(torch.cat([x, alt_att], dim=1))


class SVNet(nn.Module):
    """The full policy; see the module docstring. Submodules: history, theta_head, vision, command.

    `StateSVNet` subclasses it with vision None and a goal input in place of the image (`make_svnet` picks by
    cfg.command_input)."""

    command_input = "vision"

    def __init__(self, cfg: SVNetParams) -> None:
        super().__init__()
        require(cfg.command_input == self.command_input, CheckpointError,
                f"{type(self).__name__} reads command_input {self.command_input!r}, the config says "
                f"{cfg.command_input!r}; build it with make_svnet(cfg)")
        self.cfg = cfg
        hd = history_dim(cfg.history_steps)
        vision = cfg.command_input == "vision"
        self.history = mlp([hd, *cfg.history_hidden, cfg.latent_dim])
        self.theta_head = nn.Linear(cfg.latent_dim, THETA_DIM)
        self.vision = VisionEncoder(cfg) if vision else None
        feature = cfg.vision_dim if vision else GOAL_DIM
        self.command = mlp([ONBOARD_DIM + cfg.latent_dim + feature, *cfg.command_hidden, ACTION_DIM], cfg.dropout)
        self.normalized = ("history", "onboard", "image" if vision else "goal", "theta", "action")
        dims = {"history": hd, "onboard": ONBOARD_DIM, "image": 3, "goal": GOAL_DIM, "theta": THETA_DIM,
                "action": ACTION_DIM}
        for name in self.normalized:
            self.register_buffer(f"{name}_mean", torch.zeros(dims[name]))
            self.register_buffer(f"{name}_std", torch.ones(dims[name]))

    # -- normalisation ---------------------------------------------------------------------------
    def set_normalization(self, stats: dict[str, tuple[torch.Tensor, torch.Tensor]]) -> None:
        """stats: name -> (mean, std) for history, onboard, image (of x/255; goal m for StateSVNet), theta, action."""
        for name, (mean, std) in stats.items():
            getattr(self, f"{name}_mean").copy_(torch.as_tensor(mean, dtype=torch.float32))
            getattr(self, f"{name}_std").copy_(torch.as_tensor(std, dtype=torch.float32).clamp_min(STD_FLOOR))

    def _norm(self, name: str, x: torch.Tensor) -> torch.Tensor:
        return (x - getattr(self, f"{name}_mean")) / getattr(self, f"{name}_std")

    def normalize_target(self, name: str, x: torch.Tensor) -> torch.Tensor:
        """Raw theta [B, 2] or action [B, 4] -> training-normalised units (the losses are MSE in these)."""
        return self._norm(name, x)

    def normalize(self, name: str, x: torch.Tensor) -> torch.Tensor:
        """Raw history [B, 15K] or onboard [B, 8] (or a target) -> the normalised units the layers see."""
        return self._norm(name, x)

    # -- forward passes --------------------------------------------------------------------------
    def latent(self, history: torch.Tensor) -> torch.Tensor:
        """history: [B, 15K] raw -> z [B, latent_dim]."""
        return self.history(self._norm("history", history))

    def theta_normalized(self, history: torch.Tensor) -> torch.Tensor:
        """Stage-1 output: θ̂ in normalised units [B, 2]."""
        return self.theta_head(self.latent(history))

    def predict_theta(self, history: torch.Tensor) -> torch.Tensor:
        """θ̂ = [mass kg, k_th N] [B, 2]."""
        return self.theta_normalized(history) * self.theta_std + self.theta_mean

    def image_normalized(self, image: torch.Tensor) -> torch.Tensor:
        """image [B, 3, H, W] uint8 (0..255) or float in the same 0..255 scale -> training-normalised float."""
        return (image.to(torch.float32) / 255.0 - self.image_mean[:, None, None]) / self.image_std[:, None, None]

    def image_from_pixel_sums(self, sums: torch.Tensor) -> torch.Tensor:
        """sums [B, H/p, W/p, 3] of p x p uint8 pixel blocks (pixel-major; p = vision_input_pool) -> the
        normalised, input-pooled image [B, 3, H/p, W/p] (channels-last strides) `command_from_normalized` takes.

        Equals the input pool of `image_normalized` (both are affine per channel), to float rounding.
        """
        p = self.cfg.vision_input_pool
        scale = 1.0 / (255.0 * p * p * self.image_std)
        return torch.addcmul(-self.image_mean / self.image_std, sums.to(torch.float32), scale).permute(0, 3, 1, 2)

    def command_from_normalized(self, onboard: torch.Tensor, latent: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
        """Stage-2 head on normalised inputs: onboard [B, 8], history latent [B, latent_dim], image [B, 3, H/p, W/p]
        normalised and input-pooled -> command in normalised units [B, 4]. Training's fast path enters here."""
        return self.command_and_feature(onboard, latent, image)[0]

    def command_and_feature(self, onboard: torch.Tensor, latent: torch.Tensor,
                            image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """`command_from_normalized` and the vision feature f [B, vision_dim] it read (training's goal probe)."""
        f = self.vision.encode(image, torch.cat([onboard[:, 0:1], onboard[:, 4:8]], dim=1))
        return self.command(torch.cat([onboard, latent, f], dim=1)), f

    def command_normalized(self, history: torch.Tensor, image: torch.Tensor, onboard: torch.Tensor) -> torch.Tensor:
        """Stage-2 output in normalised units [B, 4]; image uint8 (0..255) or float in the same 0..255 scale."""
        img = self.image_normalized(image)
        if self.vision.input_pooled:
            img = self.vision.cnn[0](img)
        return self.command_from_normalized(self._norm("onboard", onboard), self.latent(history), img)

    def forward(self, history: torch.Tensor, image: torch.Tensor, onboard: torch.Tensor) -> torch.Tensor:
        """history [B, 15K], image [B, 3, H, W], onboard [B, 8] raw -> command [B, 4] raw."""
        return self.command_normalized(history, image, onboard) * self.action_std + self.action_mean


class StateSVNet(SVNet):
    """SV-Net with the true goal position in the body frame in place of the vision feature (command_input "state").

    The command head reads [onboard (8), z, goal (3)] normalised (the goal with its own training statistics);
    everything else is SVNet's. `forward(history, goal, onboard)`: goal [B, 3] body FRD m (`goal_in_body`).
    """

    command_input = "state"

    @classmethod
    def from_history(cls, model: SVNet) -> StateSVNet:
        """A state model carrying `model`'s trained history encoder, θ head and their normalisation (history,
        onboard, θ, action); command head fresh, goal statistics unset (set them from the training split)."""
        out = cls(SVNetParams(**{**model.cfg.to_dict(), "command_input": "state"}))
        out.history.load_state_dict(model.history.state_dict())
        out.theta_head.load_state_dict(model.theta_head.state_dict())
        with torch.no_grad():
            for name in ("history", "onboard", "theta", "action"):
                for part in ("mean", "std"):
                    getattr(out, f"{name}_{part}").copy_(getattr(model, f"{name}_{part}"))
        return out.to(next(model.parameters()).device)

    def command_from_normalized(self, onboard: torch.Tensor, latent: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Normalised onboard [B, 8], history latent [B, latent_dim], goal [B, 3] -> normalised command [B, 4]."""
        return self.command(torch.cat([onboard, latent, goal], dim=1))

    def command_normalized(self, history: torch.Tensor, goal: torch.Tensor, onboard: torch.Tensor) -> torch.Tensor:
        """Stage-2 output in normalised units [B, 4] from raw history, goal [B, 3] body m and onboard."""
        return self.command_from_normalized(self._norm("onboard", onboard), self.latent(history),
                                            self._norm("goal", goal.to(torch.float32)))

    def forward(self, history: torch.Tensor, goal: torch.Tensor, onboard: torch.Tensor) -> torch.Tensor:
        """history [B, 15K], goal [B, 3] body FRD m, onboard [B, 8] raw -> command [B, 4] raw."""
        return self.command_normalized(history, goal, onboard) * self.action_std + self.action_mean


def make_svnet(cfg: SVNetParams) -> SVNet:
    """The network cfg.command_input asks for: SVNet ("vision") or StateSVNet ("state")."""
    return (StateSVNet if cfg.command_input == "state" else SVNet)(cfg)


# ----------------------------------------------------------------------------------------------
# Checkpoints
# ----------------------------------------------------------------------------------------------
_ARCH_NAMES = {"vision_dim": "vision width", "latent_dim": "history latent width", "history_steps": "history steps"}


def save_checkpoint(model: SVNet, path: str | os.PathLike[str], stage: str, meta: dict[str, Any]) -> Path:
    """Write {format, version, stage, config, meta, state_dict} atomically; meta must be JSON-able."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "stage": stage,
        "config": model.cfg.to_dict(), "meta": json.loads(json.dumps(meta)),
        "state_dict": {k: v.detach().cpu().contiguous().clone() for k, v in model.state_dict().items()},  # NCHW
    }
    tmp = p.with_name(f".{p.name}.tmp")
    torch.save(payload, tmp)
    os.replace(tmp, p)
    return p


def read_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Load a checkpoint dict with weights_only=True (no unpickling of arbitrary objects)."""
    p = Path(path)
    require(p.is_file(), CheckpointError, f"no checkpoint at {p}; train the policy first")
    try:
        ck = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises pickle / runtime errors for foreign or damaged files
        raise CheckpointError(f"{p} is not a loadable SV-Net checkpoint ({type(e).__name__}); retrain it") from e
    require(isinstance(ck, dict) and ck.get("format") == CHECKPOINT_FORMAT, CheckpointError,
            f"{p} is not an SV-Net checkpoint (format {ck.get('format') if isinstance(ck, dict) else type(ck)})")
    require(ck.get("version") == CHECKPOINT_VERSION, CheckpointError,
            f"{p} has checkpoint version {ck.get('version')}, this code reads {CHECKPOINT_VERSION}; retrain it")
    return ck


def check_architecture(found: SVNetParams, expected: SVNetParams, where: str) -> None:
    """Raise CheckpointError naming the first architecture key (not dropout) on which the two differ."""
    a, b = found.to_dict(), expected.to_dict()
    if (a["image_height"], a["image_width"]) != (b["image_height"], b["image_width"]):
        raise CheckpointError(
            f"{where} takes {a['image_height']}x{a['image_width']} images, but {b['image_height']}x"
            f"{b['image_width']} are asked for (dataset.image_height/image_width); retrain on data of that size"
        )
    for key in a:
        if key != "dropout" and a[key] != b[key]:
            name = _ARCH_NAMES.get(key, key)
            raise CheckpointError(
                f"checkpoint {where} was trained with {name} {a[key]}, config asks {b[key]} (train.{key}); "
                f"retrain or use the matching config"
            )


def load_checkpoint(path: str | os.PathLike[str], expected: SVNetParams | None = None) -> tuple[SVNet, dict]:
    """Checkpoint -> (model in eval mode on CPU: SVNet, or StateSVNet for command_input "state"; checkpoint dict
    without the weights).

    expected: the architecture the caller wants; a mismatch raises CheckpointError naming the key
    """
    ck = read_checkpoint(path)
    cfg = SVNetParams.from_dict(ck["config"], str(path))
    if expected is not None:
        check_architecture(cfg, expected, str(path))
        cfg = SVNetParams(**{**cfg.to_dict(), "dropout": expected.dropout})
    model = make_svnet(cfg)
    try:
        model.load_state_dict(ck["state_dict"])
    except RuntimeError as e:
        raise CheckpointError(f"{path}: weights do not fit its own config ({str(e).splitlines()[0]}); retrain") from e
    model.eval()
    return model, {k: v for k, v in ck.items() if k != "state_dict"}
