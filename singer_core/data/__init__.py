"""Zarr dataset of expert demonstrations: schema, atomic shard writer, reader, PyTorch dataset.

`WindowDataset` and its helpers live in `singer_core.data.torch_dataset` and are loaded on first use,
so writing or reading data does not import torch.
"""

from __future__ import annotations

from typing import Any

from singer_core.data.reader import SingerDataset, split_by_trajectory
from singer_core.data.schema import (
    ARRAY_NAMES,
    ARRAYS,
    EXPERT_SOURCE,
    ID_KEYS,
    SCHEMA_VERSION,
    WINDOW_KEYS,
    DatasetError,
    DatasetParams,
    validate_batch,
)
from singer_core.data.verify import VerifyReport, content_digest, verify_dataset
from singer_core.data.writer import ShardWriter, finalize_dataset, list_parts

_TORCH_NAMES = ("WindowDataset", "history_horizon_steps", "delta_steps_from_timestamps")

__all__ = [
    "ARRAYS",
    "ARRAY_NAMES",
    "EXPERT_SOURCE",
    "ID_KEYS",
    "SCHEMA_VERSION",
    "WINDOW_KEYS",
    "DatasetError",
    "DatasetParams",
    "ShardWriter",
    "VerifyReport",
    "SingerDataset",
    "content_digest",
    "finalize_dataset",
    "list_parts",
    "split_by_trajectory",
    "validate_batch",
    "verify_dataset",
    *_TORCH_NAMES,
]


def __getattr__(name: str) -> Any:
    if name in _TORCH_NAMES:
        from singer_core.data import torch_dataset

        return getattr(torch_dataset, name)
    raise AttributeError(f"module 'singer_core.data' has no attribute {name!r}")
