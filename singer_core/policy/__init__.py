"""SV-Net policy: modules, the shared feature builder, two-stage training, ONNX export, on-board runtime;
`StateSVNet` and `state_input` are the state variant (the body-frame goal in place of vision).

`svnet` and `features` need only torch/numpy; `export` imports onnx/onnxruntime when called; `params` (the
config dataclasses) needs neither. Every name loads its submodule on first use (`singer_core.lazy`).
"""

from __future__ import annotations

from singer_core.lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "params": ("CheckpointError", "RuntimeParams", "SVNetArch", "SVNetParams", "TrainParams"),
    "export": ("ExportError", "OnnxReport", "export_onnx", "onnx_parity_and_latency", "onnx_session"),
    "features": (
        "ONBOARD_COLUMNS", "ONBOARD_DIM", "STEP_COLUMNS", "STEP_FEATURES", "FeatureError", "PolicyInputs",
        "WindowBatches", "collate_items", "history_delta_steps", "history_dim", "history_features",
        "inputs_from_items", "onboard_from_state", "policy_inputs",
    ),
    "runtime": ("PolicyRuntime", "PolicyRuntimeError", "RuntimeState"),
    "state_input": ("GOAL_DIM", "goal_in_body"),
    "svnet": ("SVNet", "StateSVNet", "check_architecture", "load_checkpoint", "make_svnet", "read_checkpoint",
              "save_checkpoint"),
    "train": ("TrainResult", "compute_normalization", "evaluate", "train"),
})
