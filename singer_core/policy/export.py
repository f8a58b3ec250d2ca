"""ONNX export of the full SV-Net policy and a parity/latency check against PyTorch.

Graph: inputs history [B, 15K] float32, image [B, 3, H, W] uint8 (or float32 0..255), onboard [B, 8]
float32 -> command [B, 4] float32 [normalized thrust, ω body rad/s]; B is dynamic. The normalisation
buffers are folded in, so the graph takes raw physical inputs. The model config and the training
mean command travel as ONNX metadata (`singer.config`, `singer.action_mean`) for the runtime.
The state variant (`StateSVNet`) takes goal [B, 3] float32 (body-frame goal m) in place of the image.
"""

from __future__ import annotations

import copy
import json
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from singer_core.errors import SingerError, require
from singer_core.policy.features import ONBOARD_DIM, history_dim
from singer_core.policy.state_input import GOAL_DIM
from singer_core.policy.svnet import SVNet
from singer_core.threads import torch_threads

INPUT_NAMES = ("history", "image", "onboard")
STATE_INPUT_NAMES = ("history", "goal", "onboard")
OUTPUT_NAME = "command"
IMAGE_DTYPES = ("uint8", "float32")


class ExportError(SingerError):
    """The policy cannot be exported or the exported graph disagrees with PyTorch."""


def input_names(model: SVNet) -> tuple[str, ...]:
    """The graph's (and `forward`'s) inputs in order: INPUT_NAMES, or STATE_INPUT_NAMES for the state variant."""
    return STATE_INPUT_NAMES if model.cfg.command_input == "state" else INPUT_NAMES


def example_inputs(model: SVNet, batch: int, seed: int = 0, image_dtype: str = "uint8") -> dict[str, np.ndarray]:
    """Random raw inputs of the model's shapes: history/onboard (and goal) around the training statistics."""
    rng = np.random.default_rng(seed)
    cfg = model.cfg

    def around(name: str, dim: int) -> np.ndarray:
        mean = getattr(model, f"{name}_mean").detach().cpu().numpy()
        std = getattr(model, f"{name}_std").detach().cpu().numpy()
        return (mean + std * rng.standard_normal((batch, dim))).astype(np.float32)

    if cfg.command_input == "state":
        return {"history": around("history", history_dim(cfg.history_steps)), "goal": around("goal", GOAL_DIM),
                "onboard": around("onboard", ONBOARD_DIM)}
    image = rng.integers(0, 256, size=(batch, 3, cfg.image_height, cfg.image_width), dtype=np.uint8)
    return {"history": around("history", history_dim(cfg.history_steps)),
            "image": image if image_dtype == "uint8" else image.astype(np.float32),
            "onboard": around("onboard", ONBOARD_DIM)}


def export_onnx(model: SVNet, path: str | os.PathLike[str], image_dtype: str = "uint8", opset: int = 17) -> Path:
    """Write the policy as ONNX to `path` (atomically); returns the path."""
    require(image_dtype in IMAGE_DTYPES, ExportError, f"image_dtype must be one of {list(IMAGE_DTYPES)}, "
            f"got {image_dtype!r}")
    import onnx

    m = copy.deepcopy(model).cpu().eval()
    ex = {k: torch.from_numpy(v) for k, v in example_inputs(m, 2, image_dtype=image_dtype).items()}
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.tmp")
    names = input_names(m)
    dyn = {k: {0: "batch"} for k in (*names, OUTPUT_NAME)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter is deprecated; onnxscript is not a dependency
        torch.onnx.export(m, tuple(ex[k] for k in names), str(tmp), input_names=list(names),
                          output_names=[OUTPUT_NAME], dynamic_axes=dyn, opset_version=opset, dynamo=False)
    proto = onnx.load(str(tmp))
    for key, value in (("singer.config", json.dumps(m.cfg.to_dict())),
                       ("singer.action_mean", json.dumps(m.action_mean.tolist())),
                       ("singer.image_dtype", image_dtype)):
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(proto)
    onnx.save(proto, str(tmp))
    os.replace(tmp, p)
    return p


def onnx_session(path: str | os.PathLike[str], threads: int = 1):  # -> onnxruntime.InferenceSession
    """CPU onnxruntime session; `threads` intra-op threads (1 mimics an on-board core)."""
    import onnxruntime as ort

    p = Path(path)
    require(p.is_file(), ExportError, f"no ONNX policy at {p}; run the export stage first")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    return ort.InferenceSession(str(p), sess_options=opts, providers=["CPUExecutionProvider"])


@dataclass(frozen=True)
class OnnxReport:
    """Parity (max |ONNX - torch| over a random batch) and batch-1 per-step latency in ms."""

    max_abs_diff: float
    batch: int
    torch_ms_median: float
    torch_ms_p90: float
    onnx_ms_median: float
    onnx_ms_p90: float

    @property
    def speedup(self) -> float:
        """torch median / onnxruntime median latency."""
        return self.torch_ms_median / self.onnx_ms_median


def _latency_ms(fn, iters: int, warmup: int) -> np.ndarray:
    for _ in range(warmup):
        fn()
    out = np.empty(iters)
    for i in range(iters):
        t0 = time.perf_counter()
        fn()
        out[i] = (time.perf_counter() - t0) * 1e3
    return out


def onnx_parity_and_latency(
    model: SVNet, onnx_path: str | os.PathLike[str], batch: int = 8, iters: int = 200, warmup: int = 20,
    seed: int = 0, threads: int = 1, tol: float | None = None,
) -> OnnxReport:
    """Compare ONNX and PyTorch outputs on a random batch and time one batch-1 step of each on CPU.

    tol: raise ExportError when the max abs difference exceeds it (None: only report)
    """
    m = copy.deepcopy(model).cpu().eval()
    sess = onnx_session(onnx_path, threads)
    dtype = {"tensor(uint8)": "uint8"}.get(sess.get_inputs()[1].type, "float32")
    feeds = example_inputs(m, batch, seed, dtype)
    names = input_names(m)
    with torch.no_grad():
        ref = m(*(torch.from_numpy(feeds[k]) for k in names)).numpy()
    got = sess.run([OUTPUT_NAME], feeds)[0]
    diff = float(np.abs(got - ref).max())
    if tol is not None and not diff <= tol:
        raise ExportError(f"{onnx_path}: ONNX output differs from PyTorch by {diff:.3g} > {tol:.3g}; re-export")
    one = {k: v[:1] for k, v in feeds.items()}
    one_t = tuple(torch.from_numpy(one[k]) for k in names)
    with torch_threads(threads), torch.inference_mode():
        t_torch = _latency_ms(lambda: m(*one_t), iters, warmup)
    t_onnx = _latency_ms(lambda: sess.run([OUTPUT_NAME], one), iters, warmup)
    return OnnxReport(diff, batch, float(np.median(t_torch)), float(np.percentile(t_torch, 90)),
                      float(np.median(t_onnx)), float(np.percentile(t_onnx, 90)))
