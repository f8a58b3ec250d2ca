"""Read, write and place standard INRIA 3D Gaussian Splatting PLY files.

Layout (one ``vertex`` element, one row per Gaussian, every property a float32 scalar):
``x y z [nx ny nz] f_dc_0..2 f_rest_0..(3*(K-1)-1) opacity scale_0..2 rot_0..3``.
``f_rest`` is channel-major (all higher-order coefficients of R, then of G, then of B: INRIA's
``features_rest.transpose(1, 2).flatten(1)``), ``opacity`` is a logit, ``scale_*`` are log standard
deviations and ``rot_*`` is an unnormalised quaternion in w x y z order.

The reader is our own NumPy header parser + ``np.frombuffer`` (not plyfile) because every bad
file must fail with one line naming the file and the exact problem (missing property names,
expected vs found bytes, which property holds NaN) before anything large is allocated.
"""

from __future__ import annotations

import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.special import expit

from singer_core.errors import ConfigError, PlyError, SceneError
from singer_core.geometry import quat_from_euler, quat_mul, quat_normalize, quat_to_rotmat
from singer_core.scene.gaussian_scene import GaussianScene
from singer_core.scene.sh import MAX_SH_DEGREE, num_sh_coeffs, rotate_sh, sh_degree_of

ASSET_DIR = Path(__file__).resolve().parent / "assets"
MAX_HEADER_BYTES = 1 << 20
_OPACITY_LO = float(np.finfo(np.float32).tiny)
_OPACITY_HI = float(np.nextafter(np.float32(1.0), np.float32(0.0)))

# PLY scalar type names (both spellings of the spec) -> little-endian NumPy dtypes.
_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "<i2", "int16": "<i2", "ushort": "<u2", "uint16": "<u2",
    "int": "<i4", "int32": "<i4", "uint": "<u4", "uint32": "<u4",
    "float": "<f4", "float32": "<f4", "double": "<f8", "float64": "<f8",
}  # fmt: skip
_REQUIRED = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1", "scale_2",
             "rot_0", "rot_1", "rot_2", "rot_3"]  # fmt: skip
_F_REST = re.compile(r"f_rest_(\d+)$")


@dataclass
class PlyGaussians:
    """Gaussians as stored in a 3DGS PLY, in the activated form GaussianScene uses.

    means: [N, 3] float32 metres (asset frame until placed)
    quats: [N, 4] float32 xyzw, unit, local-to-world
    log_scales: [N, 3] float32 log standard deviation (metres)
    opacities: [N] float32 in (0, 1) (sigmoid of the stored logit)
    sh: [N, K, 3] float32, K = (degree + 1) ** 2, sh[:, 0] = f_dc
    """

    means: np.ndarray
    quats: np.ndarray
    log_scales: np.ndarray
    opacities: np.ndarray
    sh: np.ndarray

    def __post_init__(self) -> None:
        for key in ("means", "quats", "log_scales", "opacities", "sh"):
            setattr(self, key, np.ascontiguousarray(getattr(self, key), dtype=np.float32))
        n = self.means.shape[0] if self.means.ndim == 2 else -1
        want = {"means": (n, 3), "quats": (n, 4), "log_scales": (n, 3), "opacities": (n,)}
        for key, shape in want.items():
            if getattr(self, key).shape != shape:
                raise SceneError(f"PlyGaussians.{key} has shape {getattr(self, key).shape}, expected {shape}")
        sh = self.sh
        if sh.ndim != 3 or sh.shape[0] != n or sh.shape[2] != 3 or sh.shape[1] not in (1, 4, 9, 16):
            raise SceneError(f"PlyGaussians.sh has shape {sh.shape}, expected ({n}, K, 3) with K in 1, 4, 9, 16")

    @property
    def num_gaussians(self) -> int:
        return int(self.means.shape[0])

    @property
    def sh_degree(self) -> int:
        return sh_degree_of(self.sh.shape[1])


# --- reading ----------------------------------------------------------------------------------
@dataclass
class _Element:
    name: str
    count: int
    props: list[tuple[str, str]]  # (name, PLY type); list properties carry type "list"


def _read_header(path: Path, f) -> tuple[str, list[_Element], int]:
    """Parse the ASCII header. Returns (format, elements, byte offset of the body)."""
    head = f.read(64 * 1024)
    if not (head.startswith(b"ply\n") or head.startswith(b"ply\r\n")):
        raise PlyError(f"{path}: not a PLY file (wrong magic {head[:4]!r}, expected b'ply\\n'); pass a 3DGS .ply file")
    m = re.search(rb"(?:^|\n)end_header\r?\n", head)
    while m is None and len(head) < MAX_HEADER_BYTES:
        more = f.read(64 * 1024)
        if not more:
            break
        head += more
        m = re.search(rb"(?:^|\n)end_header\r?\n", head)
    if m is None:
        raise PlyError(f"{path}: PLY header has no 'end_header' line within {MAX_HEADER_BYTES} bytes; file is corrupt")
    try:
        lines = head[: m.start()].decode("ascii").splitlines()
    except UnicodeDecodeError as e:
        raise PlyError(f"{path}: PLY header is not ASCII ({e}); file is corrupt") from e
    fmt, elements = None, []
    for i, line in enumerate(lines[1:], start=2):
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format" and len(tok) == 3:
            fmt = tok[1]
        elif tok[0] == "element" and len(tok) == 3:
            try:
                count = int(tok[2])
            except ValueError:
                count = -1
            if count < 0:
                raise PlyError(f"{path}: header line {i} '{line}' has an invalid element count")
            elements.append(_Element(tok[1], count, []))
        elif tok[0] == "property" and elements and len(tok) == 3:
            elements[-1].props.append((tok[2], tok[1]))
        elif tok[0] == "property" and elements and len(tok) == 5 and tok[1] == "list":
            elements[-1].props.append((tok[4], "list"))
        else:
            raise PlyError(f"{path}: header line {i} '{line}' is not a valid PLY header line")
    if fmt not in ("binary_little_endian", "ascii"):
        raise PlyError(f"{path}: PLY format '{fmt}' is not supported; re-export as binary_little_endian (or ascii)")
    return fmt, elements, m.end()


def _vertex_layout(path: Path, elements: list[_Element]) -> tuple[int, _Element, np.dtype, int]:
    """Validate the vertex element. Returns (index, element, row dtype, number of f_rest properties)."""
    idx = next((i for i, e in enumerate(elements) if e.name == "vertex"), None)
    if idx is None:
        raise PlyError(f"{path}: PLY has no 'vertex' element (elements: {[e.name for e in elements]}); not a 3DGS file")
    vert = elements[idx]
    names = [p for p, _ in vert.props]
    dup = sorted({p for p in names if names.count(p) > 1})
    if dup:
        raise PlyError(f"{path}: vertex properties {dup} appear more than once")
    missing = [p for p in _REQUIRED if p not in names]
    if missing:
        raise PlyError(f"{path}: missing required vertex properties: {', '.join(missing)}; not a 3DGS PLY")
    for p, t in vert.props:
        if t == "list":
            raise PlyError(f"{path}: vertex property '{p}' is a list; 3DGS vertices hold scalar properties only")
        if t not in _PLY_TYPES:
            raise PlyError(f"{path}: vertex property '{p}' has unsupported type '{t}'; use float (or double)")
        if (p in _REQUIRED or _F_REST.match(p)) and _PLY_TYPES[t] not in ("<f4", "<f8"):
            raise PlyError(f"{path}: vertex property '{p}' has type '{t}'; 3DGS properties must be float or double")
    rest = sorted(int(_F_REST.match(p).group(1)) for p in names if _F_REST.match(p))
    allowed = [3 * (num_sh_coeffs(d) - 1) for d in range(MAX_SH_DEGREE + 1)]
    if rest != list(range(len(rest))) or len(rest) not in allowed:
        raise PlyError(
            f"{path}: inconsistent f_rest properties (found {len(rest)}, indices {_span(rest)}); "
            f"SH degree 0-{MAX_SH_DEGREE} needs f_rest_0..f_rest_(n-1) with n in {allowed}"
        )
    dtype = np.dtype([(p, _PLY_TYPES[t]) for p, t in vert.props])
    return idx, vert, dtype, len(rest)


def _span(idx: list[int]) -> str:
    return "none" if not idx else f"{idx[0]}..{idx[-1]}"


def _read_binary(path: Path, f, body_start: int, elements, idx: int, dtype: np.dtype) -> np.ndarray:
    offset = body_start
    for e in elements[:idx]:
        if any(t == "list" or t not in _PLY_TYPES for _, t in e.props):
            raise PlyError(f"{path}: element '{e.name}' before 'vertex' has list/unknown properties; cannot skip it")
        offset += e.count * np.dtype([(p, _PLY_TYPES[t]) for p, t in e.props]).itemsize
    count = elements[idx].count
    expected = count * dtype.itemsize
    available = max(path.stat().st_size - offset, 0)
    if expected > available:
        raise PlyError(
            f"{path}: body is truncated: expected {expected:,} bytes ({count:,} vertices x {dtype.itemsize} bytes), "
            f"found {available:,} ({available // dtype.itemsize:,} complete vertices); re-export the file"
        )
    f.seek(offset)
    buf = f.read(expected)
    if len(buf) != expected:
        raise PlyError(f"{path}: read {len(buf):,} of {expected:,} vertex bytes; the file changed or is unreadable")
    return np.frombuffer(buf, dtype=dtype, count=count)


def _read_ascii(path: Path, f, body_start: int, elements, idx: int, dtype: np.dtype) -> np.ndarray:
    f.seek(body_start)
    lines = [ln for ln in f.read().decode("ascii", errors="replace").splitlines() if ln.strip()]
    skip = sum(e.count for e in elements[:idx])
    count, width = elements[idx].count, len(dtype.names)
    rows = lines[skip : skip + count]
    if len(rows) < count:
        raise PlyError(f"{path}: body is truncated: expected {count:,} vertex lines, found {len(rows):,}")
    tokens = [r.split() for r in rows]
    bad = next((i for i, t in enumerate(tokens) if len(t) != width), None)
    if bad is not None:
        raise PlyError(f"{path}: vertex {bad} has {len(tokens[bad])} values, expected {width}")
    try:
        flat = np.array(tokens, dtype=np.float64).reshape(count, width)
    except ValueError as e:
        raise PlyError(f"{path}: vertex data holds a non-numeric value ({e})") from e
    out = np.empty(count, dtype=dtype)
    for j, name in enumerate(dtype.names):
        out[name] = flat[:, j]
    return out


def _column(path: Path, data: np.ndarray, names: list[str]) -> np.ndarray:
    """Stack named properties into [N, len(names)] (float32 unless stored as double), rejecting NaN/Inf
    with the property name."""
    cols = np.stack([data[n] for n in names], axis=-1) if names else np.zeros((len(data), 0), np.float32)
    finite = np.isfinite(cols)
    if not finite.all():
        j = int(np.argmin(finite.all(axis=0)))
        rows = np.flatnonzero(~finite[:, j])
        raise PlyError(
            f"{path}: property '{names[j]}' has {rows.size:,} NaN/Inf values (first at vertex {rows[0]}); "
            "the asset is corrupt or diverged in training"
        )
    return cols


def read_ply(path: str | os.PathLike, max_gaussians: int = 20_000_000) -> PlyGaussians:
    """Load a 3DGS PLY (binary_little_endian or ascii). Raises PlyError on any malformed input."""
    path = Path(path)
    if not path.is_file():
        raise PlyError(f"{path}: PLY file does not exist; check the path (see asset_path for packaged assets)")
    with open(path, "rb") as f:
        fmt, elements, body_start = _read_header(path, f)
        idx, vert, dtype, n_rest = _vertex_layout(path, elements)
        if vert.count > max_gaussians:
            raise PlyError(
                f"{path}: element vertex count {vert.count:,} exceeds max_gaussians={max_gaussians:,} (the reader's "
                "limit); a corrupt header or an oversized asset: re-export, downsample or split it into several objects"
            )
        reader = _read_binary if fmt == "binary_little_endian" else _read_ascii
        data = reader(path, f, body_start, elements, idx, dtype)

    n = vert.count
    means = _column(path, data, ["x", "y", "z"])
    dc = _column(path, data, ["f_dc_0", "f_dc_1", "f_dc_2"])
    rest = _column(path, data, [f"f_rest_{i}" for i in range(n_rest)])
    logit = _column(path, data, ["opacity"])[:, 0]
    log_scales = _column(path, data, ["scale_0", "scale_1", "scale_2"])
    wxyz = _column(path, data, ["rot_0", "rot_1", "rot_2", "rot_3"]).astype(np.float64)
    norm = np.linalg.norm(wxyz, axis=1)
    if n and not (norm > 1e-12).all():
        raise PlyError(f"{path}: rot_0..rot_3 is a zero quaternion at vertex {int(np.argmin(norm > 1e-12))}")
    k = n_rest // 3 + 1
    sh = np.empty((n, k, 3), np.float32)
    sh[:, 0] = dc
    sh[:, 1:] = rest.reshape(n, 3, k - 1).transpose(0, 2, 1)  # channel-major on disk
    return PlyGaussians(
        means=means,
        quats=wxyz[:, [1, 2, 3, 0]] / norm[:, None],
        log_scales=log_scales,
        opacities=np.clip(expit(logit.astype(np.float64)), _OPACITY_LO, _OPACITY_HI),
        sh=sh,
    )


# --- writing ----------------------------------------------------------------------------------
def write_ply(path: str | os.PathLike, g: PlyGaussians) -> Path:
    """Write ``g`` as a standard INRIA binary PLY (with zero normals), atomically (temp file + rename)."""
    path = Path(path)
    n, k = g.num_gaussians, g.sh.shape[1]
    for key in ("means", "quats", "log_scales", "opacities", "sh"):
        if not np.isfinite(getattr(g, key)).all():
            raise PlyError(f"{path}: refusing to write: {key} contains NaN or Inf")
    op = np.clip(g.opacities.astype(np.float64), _OPACITY_LO, _OPACITY_HI)
    cols = [
        g.means,
        np.zeros((n, 3), np.float32),
        g.sh[:, 0],
        g.sh[:, 1:].transpose(0, 2, 1).reshape(n, 3 * (k - 1)),
        (np.log(op) - np.log1p(-op))[:, None],
        g.log_scales,
        g.quats[:, [3, 0, 1, 2]],
    ]
    body = np.ascontiguousarray(np.concatenate(cols, axis=1), dtype="<f4")
    names = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    names += [f"f_rest_{i}" for i in range(3 * (k - 1))]
    names += ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {n}"]
    header += [f"property float {p}" for p in names] + ["end_header"]
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(("\n".join(header) + "\n").encode("ascii"))
            f.write(body.tobytes())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


# --- placement and conversion -----------------------------------------------------------------
def place_gaussians(
    g: PlyGaussians, scale: float, rotation_deg: list[float], translation: list[float], recenter: bool
) -> PlyGaussians:
    """Scale, rotate and translate an asset into the world (z down), keeping its look.

    rotation_deg: (roll, pitch, yaw) ZYX degrees, R = Rz(yaw) Ry(pitch) Rx(roll).
    new mean = R (scale * (mean - anchor)) + translation, where with ``recenter`` the anchor is the
    point that becomes the bottom-centre once rotated (x/y centre and max-z face of the rotated
    bbox of the means, since +z is down), so the object stands on ``translation``; otherwise the
    anchor is the asset origin. Orientations become q_R ⊗ q (covariance R Σ R^T), log scales gain
    log(scale), and SH bands 1..3 are rotated so view-dependent colour turns with the object.
    """
    if not (np.isfinite(scale) and scale > 0):
        raise ConfigError(f"asset placement scale must be a finite number > 0, got {scale}")
    for key, val in (("rotation_deg", rotation_deg), ("translation", translation)):
        if len(val) != 3 or not np.isfinite(np.asarray(val, dtype=np.float64)).all():
            raise ConfigError(f"asset placement {key} must be 3 finite numbers, got {list(val)}")
    roll, pitch, yaw = np.radians(np.asarray(rotation_deg, dtype=np.float64))
    q_r = quat_from_euler(roll, pitch, yaw)
    rot = quat_to_rotmat(q_r)
    means = scale * (g.means.astype(np.float64) @ rot.T)
    if recenter and g.num_gaussians:
        lo, hi = means.min(axis=0), means.max(axis=0)
        means -= np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2]])
    means += np.asarray(translation, dtype=np.float64)
    quats = quat_normalize(quat_mul(q_r[None], g.quats.astype(np.float64)))
    return PlyGaussians(
        means=means,
        quats=quats,
        log_scales=g.log_scales + np.float32(np.log(scale)),
        opacities=g.opacities.copy(),
        sh=rotate_sh(g.sh, rot),
    )


def to_scene(g: PlyGaussians, name: str, label: str, bounds_min, bounds_max) -> GaussianScene:
    """One-object GaussianScene (object id 0 = ``label``); bounds_*: [3] navigable volume, metres."""
    ids = np.zeros(g.num_gaussians, np.int32)
    return GaussianScene(
        name=name,
        means=g.means.copy(),
        quats=g.quats.copy(),
        log_scales=g.log_scales.copy(),
        opacities=g.opacities.copy(),
        sh=g.sh.copy(),
        object_ids=ids,
        objects=GaussianScene.summarise_objects(g.means, ids, [label]),
        bounds_min=np.asarray(bounds_min, np.float64),
        bounds_max=np.asarray(bounds_max, np.float64),
    )


def from_scene(scene: GaussianScene) -> PlyGaussians:
    """The Gaussians of ``scene`` (object ids and labels dropped) for writing as a standard PLY."""
    return PlyGaussians(
        means=scene.means.copy(),
        quats=scene.quats.copy(),
        log_scales=scene.log_scales.copy(),
        opacities=scene.opacities.copy(),
        sh=scene.sh.copy(),
    )


def packaged_assets() -> list[str]:
    """File names of the PLY assets shipped in singer_core/scene/assets."""
    return sorted(p.name for p in ASSET_DIR.glob("*.ply"))


def asset_path(name: str) -> Path:
    """Resolve an asset: a bare name ('donut_fused' or 'donut_fused.ply') in the packaged asset
    dir first, else an existing absolute/relative file path (returned resolved)."""
    p = Path(name).expanduser()
    if len(p.parts) == 1 and not p.is_absolute():
        for cand in (ASSET_DIR / name, ASSET_DIR / f"{name}.ply"):
            if cand.is_file():
                return cand.resolve()
    if p.is_file():
        return p.resolve()
    raise SceneError(
        f"asset '{name}' is neither a packaged asset ({', '.join(packaged_assets()) or 'none'}) "
        "nor an existing file; pass one of those names or a path to a .ply"
    )
