"""Root-level config checks no single group can make, and confinement of written paths to the artifacts root.

Called from `SingerConfig.__post_init__`, so every composed config passes through them before any work.
Writes go under `paths.artifacts` only: a config value that would make the factory write elsewhere (a
compiled-MPC cache, a local MLflow store) is resolved and refused with the key, the value and what to
do. Remote MLflow servers (http, https, databricks, database URLs) are not local writes and pass.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

from singer_core.errors import ConfigError

_DEVICE = re.compile(r"^(cpu|cuda(:\d+)?)$")
_LOCAL_URI_SCHEMES = ("", "file", "sqlite")


def confined(key: str, value: str, root: Path) -> Path:
    """`value` resolved (relative to the working directory, like paths.artifacts); it must lie inside `root`."""
    p = Path(value).expanduser().resolve()
    if p != root and root not in p.parents:
        raise ConfigError(f"{key}={value!r} resolves to {p}, outside paths.artifacts ({root}); the factory writes only "
                          f"under the artifacts root: use a path inside it, or leave {key} empty for its default there")
    return p


def _tracking_path(uri: str) -> str | None:
    """The local file an MLflow tracking URI writes, or None for a remote store."""
    parsed = urlparse(uri)
    if parsed.scheme not in _LOCAL_URI_SCHEMES and not re.match(r"^[A-Za-z]$", parsed.scheme):  # C:\ on Windows
        return None
    if parsed.scheme == "sqlite":  # sqlite:///relative.db, sqlite:////absolute.db; sqlite:// is in memory
        return uri[len("sqlite:///"):] or None
    return parsed.path if parsed.scheme == "file" else uri


def check_root(cfg: Any) -> None:
    """Validate the root keys (seed, device, pose) and confine written paths; fills expert.cache_dir's default."""
    if not isinstance(cfg.seed, int) or isinstance(cfg.seed, bool) or cfg.seed < 0:
        raise ConfigError(f"seed must be a non-negative integer (it seeds numpy's SeedSequence), got {cfg.seed!r}")
    if not _DEVICE.match(str(cfg.device)):
        raise ConfigError(f"device must be cpu, cuda or cuda:N, got {cfg.device!r}")
    if cfg.pose and (len(cfg.pose) != 4 or not all(math.isfinite(float(v)) for v in cfg.pose)):
        raise ConfigError(f"pose must be empty or [x, y, z, yaw_deg] of 4 finite numbers, got {list(cfg.pose)}")
    if not str(cfg.paths.artifacts).strip():
        raise ConfigError("paths.artifacts is empty; set it to the output folder (conf/paths/default.yaml)")
    root = Path(cfg.paths.artifacts).expanduser().resolve()
    if cfg.expert.cache_dir:
        confined("expert.cache_dir", cfg.expert.cache_dir, root)
    else:  # compiled solvers are loaded and run: keep them out of the shared system temp folder
        cfg.expert = dataclasses.replace(cfg.expert, cache_dir=str(root / "codegen"))
    if cfg.tracking.uri:
        local = _tracking_path(cfg.tracking.uri)
        if local is not None:
            confined("tracking.uri", local, root)
