"""SV-Net policy: modules, the shared feature builder, two-stage training, ONNX export, on-board runtime;
`StateSVNet` and `state_input` are the state variant (the body-frame goal in place of vision).

`svnet` and `features` need only torch/numpy; `export` imports onnx/onnxruntime when called.
"""

from __future__ import annotations

from singer_core.policy.export import ExportError, OnnxReport, export_onnx, onnx_parity_and_latency, onnx_session
from singer_core.policy.features import (
    ONBOARD_COLUMNS,
    ONBOARD_DIM,
    STEP_COLUMNS,
    STEP_FEATURES,
    FeatureError,
    PolicyInputs,
    WindowBatches,
    collate_items,
    history_delta_steps,
    history_dim,
    history_features,
    inputs_from_items,
    onboard_from_state,
    policy_inputs,
)
from singer_core.policy.runtime import PolicyRuntime, PolicyRuntimeError, RuntimeParams, RuntimeState
from singer_core.policy.state_input import GOAL_DIM, goal_in_body
from singer_core.policy.svnet import (
    CheckpointError,
    StateSVNet,
    SVNet,
    SVNetParams,
    check_architecture,
    load_checkpoint,
    make_svnet,
    read_checkpoint,
    save_checkpoint,
)
from singer_core.policy.train import TrainParams, TrainResult, compute_normalization, evaluate, train

__all__ = [
    "GOAL_DIM",
    "ONBOARD_COLUMNS",
    "ONBOARD_DIM",
    "STEP_COLUMNS",
    "STEP_FEATURES",
    "CheckpointError",
    "ExportError",
    "FeatureError",
    "OnnxReport",
    "PolicyInputs",
    "PolicyRuntime",
    "PolicyRuntimeError",
    "RuntimeParams",
    "RuntimeState",
    "SVNet",
    "StateSVNet",
    "SVNetParams",
    "TrainParams",
    "TrainResult",
    "WindowBatches",
    "check_architecture",
    "collate_items",
    "compute_normalization",
    "evaluate",
    "export_onnx",
    "goal_in_body",
    "history_delta_steps",
    "history_dim",
    "history_features",
    "inputs_from_items",
    "load_checkpoint",
    "make_svnet",
    "onboard_from_state",
    "onnx_parity_and_latency",
    "onnx_session",
    "policy_inputs",
    "read_checkpoint",
    "save_checkpoint",
    "train",
]
