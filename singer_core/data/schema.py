"""The SINGER dataset schema: array names, dtypes, shapes, `DatasetParams` and batch validation.

One dataset is one Zarr v3 group of time-major arrays (N samples at the control rate), cut into
fixed-length windows (2 s = 40 samples at 20 Hz by default). Every array is chunked along time by one
window; the heavy per-pixel arrays (`ArraySpec.window_files`: image, semantic) are stored one window
per file (no sharding codec), so that the dataset can hard-link its parts' files, and the light ones
are sharded by `shard_windows` windows; `meta/chunk_ends` holds the cumulative end index of each
window (diffusion_policy's `episode_ends`). The writer and the reader both take their layout from
`ARRAYS` below, so the two cannot drift apart.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import math
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from singer_core.errors import ConfigError, SingerError

SCHEMA_VERSION = 2  # 2: the per-sample `source` array (0 = expert rollout, k = DAgger round k)
DATASET_FORMAT = "singer-dataset"
PART_FORMAT = "singer-dataset-part"
ID_KEYS = ("scene_id", "query_id", "tree_id", "branch_id", "rollout_id")
WINDOW_KEYS = (*ID_KEYS, "source")  # constant inside a window (each window is one rollout of one source)
EXPERT_SOURCE = 0  # `source` of expert rollouts; DAgger round k writes k
SPLIT_LEVELS = ("scene", "query", "tree", "branch", "rollout")  # what one trajectory is for a train/val split


class DatasetError(SingerError):
    """A dataset cannot be written or read: bad samples, unwritable folder, wrong or corrupt files."""


@dataclass(frozen=True)
class ArraySpec:
    """One time-major array: `trailing` is its per-sample shape ('H'/'W' = image height/width).

    window_files: stored one window per file (Zarr chunk = one window, no sharding codec) in parts and
        dataset alike, so `finalize_dataset` hard-links a part's files instead of re-encoding them; set on
        the per-pixel arrays, which hold nearly all the bytes. The others are sharded by `shard_windows`.
    """

    name: str
    dtype: str
    trailing: tuple[int | str, ...]
    dims: tuple[str, ...]
    description: str
    columns: tuple[str, ...] = ()
    window_files: bool = False


ARRAYS: tuple[ArraySpec, ...] = (
    ArraySpec("image", "uint8", (3, "H", "W"), ("sample", "channel", "y", "x"), "turbo heatmap rgb, 0..255",
              window_files=True),
    ArraySpec("semantic", "float16", ("H", "W"), ("sample", "y", "x"), "query similarity image (perception output)",
              window_files=True),
    ArraySpec(
        "state", "float32", (10,), ("sample", "state_dim"),
        "drone state: position m, velocity m/s (world, z down), attitude quaternion xyzw body FRD->world",
        ("px", "py", "pz", "vx", "vy", "vz", "qx", "qy", "qz", "qw"),
    ),
    ArraySpec(
        "action", "float32", (4,), ("sample", "action_dim"),
        "expert command: normalized collective thrust, body rates rad/s (FRD)", ("thrust", "wx", "wy", "wz"),
    ),
    ArraySpec(
        "theta", "float32", (2,), ("sample", "theta_dim"), "randomised dynamics: mass kg, k_th", ("mass", "k_th")
    ),
    ArraySpec("t", "float32", (), ("sample",), "seconds since rollout start"),
    *(ArraySpec(k, "int32", (), ("sample",), f"integer {k[:-3]} id of the sample") for k in ID_KEYS),
    ArraySpec("source", "int32", (), ("sample",), "where the sample comes from: 0 = expert rollout, k = DAgger round k"),
)
ARRAY_NAMES = tuple(a.name for a in ARRAYS)
SPECS = {a.name: a for a in ARRAYS}


@dataclass(frozen=True)
class DatasetParams:
    """Layout of the dataset on disk (config group `dataset`).

    control_hz: sample rate of every array (Hz); 20 in SINGER
    window_s: window (chunk) length in seconds; 2 s in SINGER
    window_steps: window length in samples; null derives it from window_s * control_hz (must be whole)
    shard_windows: windows per Zarr shard of the light arrays (one file per array per shard); image and semantic
        are stored one window per file (`ArraySpec.window_files`)
    compression_level: Blosc zstd level 0..9 (0 stores raw bytes)
    image_height: image rows H (pixels)
    image_width: image columns W (pixels)
    """

    control_hz: float = 20.0
    window_s: float = 2.0
    window_steps: int | None = None
    shard_windows: int = 25
    compression_level: int = 5
    image_height: int = 72
    image_width: int = 128

    def __post_init__(self) -> None:
        if not (math.isfinite(self.control_hz) and self.control_hz > 0):
            raise ConfigError(f"dataset.control_hz must be > 0 Hz, got {self.control_hz}")
        if not (math.isfinite(self.window_s) and self.window_s > 0):
            raise ConfigError(f"dataset.window_s must be > 0 seconds, got {self.window_s}")
        exact = self.window_s * self.control_hz
        if self.window_steps is None:
            if abs(exact - round(exact)) > 1e-6 or round(exact) < 1:
                raise ConfigError(
                    f"dataset.window_s * control_hz must be a whole number of samples, got "
                    f"{self.window_s} * {self.control_hz} = {exact}; set dataset.window_steps instead"
                )
        elif self.window_steps < 1:
            raise ConfigError(f"dataset.window_steps must be >= 1, got {self.window_steps}")
        elif abs(exact - self.window_steps) > 1e-6:
            raise ConfigError(
                f"dataset.window_steps={self.window_steps} disagrees with window_s * control_hz = {exact}; "
                f"set one of them consistently (window_steps: null derives it)"
            )
        if self.shard_windows < 1:
            raise ConfigError(f"dataset.shard_windows must be >= 1, got {self.shard_windows}")
        if not 0 <= self.compression_level <= 9:
            raise ConfigError(f"dataset.compression_level must be in 0..9, got {self.compression_level}")
        if self.image_height < 1 or self.image_width < 1:
            raise ConfigError(
                f"dataset.image_height/image_width must be >= 1 pixel, got {self.image_height}x{self.image_width}"
            )

    @property
    def steps(self) -> int:
        """Samples per window (the Zarr chunk length along time)."""
        return self.window_steps if self.window_steps is not None else round(self.window_s * self.control_hz)

    @property
    def shard_samples(self) -> int:
        """Samples per Zarr shard."""
        return self.steps * self.shard_windows

    def trailing_shape(self, name: str) -> tuple[int, ...]:
        """Per-sample shape of array `name`, e.g. image -> (3, H, W)."""
        dims = {"H": self.image_height, "W": self.image_width}
        return tuple(dims[d] if isinstance(d, str) else d for d in SPECS[name].trailing)


def validate_batch(
    batch: Mapping[str, np.ndarray],
    params: DatasetParams,
    where: str,
    action_low: Sequence[float] | None = None,
    action_high: Sequence[float] | None = None,
) -> dict[str, np.ndarray]:
    """Check one batch of samples against the schema and return it as contiguous arrays of the schema dtypes.

    batch: every name in `ARRAY_NAMES` -> [N, ...]; N a multiple of `params.steps`, each window one rollout;
        `source` may be left out: it then defaults to EXPERT_SOURCE (0) for every sample
    where: names the batch in error messages (e.g. "shard 3")
    action_low/high: [4] inclusive bounds on `action`, or None to skip the bounds check
    """
    if "source" not in batch and "t" in batch:
        batch = {**batch, "source": np.full(len(batch["t"]), EXPERT_SOURCE, np.int32)}
    missing = [k for k in ARRAY_NAMES if k not in batch]
    extra = [k for k in batch if k not in SPECS]
    if missing or extra:
        raise DatasetError(f"{where}: batch keys must be {list(ARRAY_NAMES)}; missing {missing}, unknown {extra}")
    n = len(batch["t"])
    lengths = {k: len(batch[k]) for k in ARRAY_NAMES}
    if len(set(lengths.values())) != 1:
        raise DatasetError(f"{where}: arrays have mismatched lengths {lengths}; every array needs one row per sample")
    w = params.steps
    if n == 0 or n % w:
        raise DatasetError(
            f"{where}: sample count {n} is not a positive multiple of the window length {w} "
            f"(dataset.window_s={params.window_s} at {params.control_hz} Hz); pad or drop the last window"
        )
    out: dict[str, np.ndarray] = {}
    for spec in ARRAYS:
        a = np.asarray(batch[spec.name])
        shape = (n, *params.trailing_shape(spec.name))
        if a.shape != shape:
            raise DatasetError(f"{where}: {spec.name} has shape {a.shape}, expected {shape}")
        if spec.dtype == "uint8" and a.dtype != np.uint8:
            raise DatasetError(f"{where}: {spec.name} must be uint8 (0..255), got {a.dtype}; convert before writing")
        if spec.dtype == "int32":
            if not np.issubdtype(a.dtype, np.integer):
                raise DatasetError(f"{where}: {spec.name} must be integers, got {a.dtype}")
            if a.min() < 0 or a.max() > np.iinfo(np.int32).max:
                raise DatasetError(f"{where}: {spec.name} must be in 0..2^31-1, got range [{a.min()}, {a.max()}]")
        converted = np.ascontiguousarray(a, dtype=spec.dtype)
        if spec.dtype.startswith("float") and not np.isfinite(converted).all():
            bad = int(np.argwhere(~np.isfinite(converted))[0][0])
            raise DatasetError(
                f"{where}: {spec.name} has NaN/inf (first at sample {bad}"
                f"{', after float16 overflow' if spec.dtype == 'float16' else ''}); fix the rollout before writing"
            )
        out[spec.name] = converted
    _check_windows(out, w, where)
    _check_physics(out, where, action_low, action_high)
    return out


def _check_windows(arrays: dict[str, np.ndarray], w: int, where: str) -> None:
    """Each window comes from one rollout (constant ids and source) and its time stamps increase."""
    for k in WINDOW_KEYS:
        win = arrays[k].reshape(-1, w)
        bad = np.flatnonzero((win != win[:, :1]).any(axis=1))
        if bad.size:
            i = int(bad[0])
            raise DatasetError(
                f"{where}: window {i} mixes {k} values {sorted(set(win[i].tolist()))}; "
                f"each {w}-sample window must come from one rollout"
            )
    t = arrays["t"].reshape(-1, w)
    bad = np.flatnonzero((np.diff(t, axis=1) <= 0).any(axis=1))
    if bad.size:
        raise DatasetError(f"{where}: t is not strictly increasing inside window {int(bad[0])}")


def _check_physics(
    arrays: dict[str, np.ndarray], where: str, low: Sequence[float] | None, high: Sequence[float] | None
) -> None:
    """Unit quaternions, positive theta, actions inside the caller's bounds."""
    qn = np.linalg.norm(arrays["state"][:, 6:10].astype(np.float64), axis=1)
    if np.any(np.abs(qn - 1.0) > 1e-3):
        i = int(np.argmax(np.abs(qn - 1.0)))
        raise DatasetError(f"{where}: state quaternion (cols 6:10, xyzw) at sample {i} has norm {qn[i]:.4f}, not 1")
    if np.any(arrays["theta"] <= 0):
        i, j = (int(v) for v in np.argwhere(arrays["theta"] <= 0)[0])
        name = SPECS["theta"].columns[j]
        raise DatasetError(f"{where}: theta[{i}, {j}] = {arrays['theta'][i, j]} ({name}) must be > 0")
    if low is None and high is None:
        return
    act = arrays["action"]
    lo = np.full(4, -np.inf) if low is None else np.asarray(low, dtype=np.float64)
    hi = np.full(4, np.inf) if high is None else np.asarray(high, dtype=np.float64)
    if lo.shape != (4,) or hi.shape != (4,) or np.any(lo > hi):
        raise DatasetError(f"{where}: action bounds must be two [4] lists with low <= high, got {low} and {high}")
    outside = (act < lo) | (act > hi)
    if outside.any():
        i, j = (int(v) for v in np.argwhere(outside)[0])
        raise DatasetError(
            f"{where}: action[{i}, {j}] = {act[i, j]:.4g} ({SPECS['action'].columns[j]}) is outside "
            f"[{lo[j]:.4g}, {hi[j]:.4g}]; clip commands in the expert or widen the bounds"
        )


def array_sha256(a: np.ndarray) -> str:
    """Hex sha256 of an array's C-order little-endian bytes (dtype and shape are checked separately)."""
    a = np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<"))
    return hashlib.sha256(memoryview(a).cast("B")).hexdigest()


def package_versions() -> dict[str, str | None]:
    """Versions of the packages that shape the bytes on disk; None where one is not installed."""
    out: dict[str, str | None] = {}
    for name in ("numpy", "zarr", "numcodecs", "torch"):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    try:
        out["singer"] = importlib.metadata.version("singer")
    except importlib.metadata.PackageNotFoundError:
        from singer_core import __version__

        out["singer"] = __version__
    return out


def git_revision() -> str | None:
    """HEAD commit of the checkout holding singer_core, or None (no git, no commits, not a checkout)."""
    root = Path(__file__).resolve().parents[2]
    try:
        res = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--verify", "--quiet", "HEAD"],
            capture_output=True, text=True, timeout=5, check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    rev = res.stdout.strip()
    return rev if res.returncode == 0 and len(rev) == 40 else None
