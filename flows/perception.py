"""`singer perception export`: the CLIPSeg backend as an ONNX model with dynamic batch, and its parity report.

The model lands at ``perception.clipseg.onnx`` (default <paths.artifacts>/perception/clipseg.onnx) and the
report beside it (``clipseg.parity.json``): max |onnx - torch| logits at batch 1 and
``perception.clipseg.parity_batch`` on random 8-bit frames of the CLIPSeg render resolution, the
query's real text embedding, providers, per-call latencies, digests of the weights and the model.
float32 on CPU (parity <= ``parity_tol``), float16 with device=cuda (``parity_tol_fp16``).
`perception.clipseg.engine=onnx` then runs the factory's perceive stage on this model.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from flows.config import load_config
from singer_core.errors import ConfigError
from singer_core.perception.clipseg import check_weights, folder_digest, load_clipseg
from singer_core.perception.clipseg_onnx import CLIPSegOnnx, export_onnx, file_digest, onnx_parity
from singer_core.perception.clipseg_preprocess import CLIPSegError
from singer_core.perception.factory import render_camera
from tasks.perception import clipseg_onnx_path


def _with_clipseg(overrides: list[str]) -> list[str]:
    """Select perception=clipseg unless the overrides pick a perception option themselves."""
    picks = [o for o in overrides if o.split("=", 1)[0].lstrip("+~") == "perception"]
    return overrides if picks else ["perception=clipseg", *overrides]


def export_clipseg(overrides: list[str] | None = None) -> dict:
    """Export, check parity, write model + report; returns a one-level summary for the CLI."""
    cfg = load_config(_with_clipseg(list(overrides or [])))
    if cfg.perception.backend != "clipseg":
        raise ConfigError(f"`singer perception export` exports CLIPSeg; got perception.backend={cfg.perception.backend} "
                          "(drop the perception= override or use perception=clipseg)")
    c = cfg.perception.clipseg
    weights = check_weights(c.weights)
    digest = folder_digest(weights)
    dtype = c.export_dtype(cfg.device)
    model = load_clipseg(weights, cfg.device, digest, dtype=dtype)
    out = export_onnx(model, clipseg_onnx_path(cfg.perception, cfg.paths.artifacts), dtype, c.opset)
    session = CLIPSegOnnx(out, cfg.device)
    tol = c.parity_tol if dtype == "float32" else c.parity_tol_fp16
    cam = render_camera(cfg.perception, cfg.camera)
    report = onnx_parity(model, session, cfg.query, c.parity_batch, (cam.height, cam.width), cfg.seed, tol)
    report |= {"onnx": str(out.resolve()), "onnx_bytes": out.stat().st_size, "onnx_digest": file_digest(out),
               "weights": str(weights.resolve()), "weights_digest": digest, "opset": c.opset,
               "inputs": {"pixel_values": ["batch", 3, model.spec.height, model.spec.width],
                          "conditional_embeddings": ["batch", model.projection_dim]},
               "outputs": {"logits": ["batch", *session.logits_hw]}}
    report_path = report_path_for(out)
    tmp = report_path.with_name(f".{report_path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(report, indent=1))
    os.replace(tmp, report_path)
    if not report["passed"]:
        raise CLIPSegError(f"{out}: ONNX logits differ from PyTorch by {report['max_abs_diff']:.3g} > {tol:.3g} "
                           f"(report {report_path}); check the onnxruntime version or export on another device")
    return {"onnx": str(out), "report": str(report_path), "dtype": dtype, "providers": ",".join(session.providers),
            "max_abs_diff": f"{report['max_abs_diff']:.3g} (tolerance {tol:.3g}, batches "
                            f"{', '.join(str(r['batch']) for r in report['batches'])})"}


def report_path_for(onnx: str | Path) -> Path:
    """Where `export_clipseg` writes the parity report of the model at ``onnx``."""
    p = Path(onnx)
    return p.with_name(p.stem + ".parity.json")
