"""Zarr dataset of expert demonstrations: schema, atomic shard writer, reader, PyTorch dataset.

Every name loads its submodule on first use (`singer_core.lazy`): `DatasetParams` comes without Zarr,
and `WindowDataset` (`torch_dataset`) is the only one that imports torch.
"""

from __future__ import annotations

from singer_core.lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "reader": ("SingerDataset", "split_by_trajectory"),
    "schema": ("ARRAY_NAMES", "ARRAYS", "EXPERT_SOURCE", "ID_KEYS", "SCHEMA_VERSION", "WINDOW_KEYS", "DatasetError",
               "DatasetParams", "validate_batch"),
    "verify": ("VerifyReport", "content_digest", "verify_dataset"),
    "writer": ("ShardWriter", "finalize_dataset", "list_parts"),
    "torch_dataset": ("WindowDataset", "history_horizon_steps", "delta_steps_from_timestamps"),
})
