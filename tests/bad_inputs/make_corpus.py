"""Regenerate the malformed PLY files of the bad-input corpus (`python -m tests.bad_inputs.make_corpus`).

Each starts from a valid 3DGS PLY of 64 Gaussians written by `write_ply` and breaks one thing; the files
are committed so the corpus is plain data, this script documents how each was made.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from singer_core.scene.ply import PlyGaussians, write_ply

HERE = Path(__file__).resolve().parent / "ply"
N = 64


def _valid() -> bytes:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(N, 4))
    g = PlyGaussians(means=rng.normal(scale=0.1, size=(N, 3)), quats=q / np.linalg.norm(q, axis=1, keepdims=True),
                     log_scales=np.full((N, 3), -4.0), opacities=np.full(N, 0.9), sh=rng.normal(size=(N, 1, 3)))
    tmp = HERE / ".valid.ply"
    write_ply(tmp, g)
    data = tmp.read_bytes()
    tmp.unlink()
    return data


def main() -> None:
    HERE.mkdir(exist_ok=True)
    valid = _valid()
    head_end = valid.index(b"end_header\n") + len(b"end_header\n")
    header, body = valid[:head_end].decode("ascii"), valid[head_end:]
    row = len(body) // N
    props = [ln.split()[-1] for ln in header.splitlines() if ln.startswith("property")]
    files = {
        "valid.ply": valid,
        "truncated.ply": valid[: head_end + int(len(body) * 0.6)],
        "wrong_types.ply": header.replace("property float x\n", "property uchar x\n").encode() + body,
        "list_property.ply": header.replace("property float opacity\n", "property list uchar float opacity\n").encode() + body,
        "huge_count.ply": header.replace(f"element vertex {N}\n", "element vertex 1000000000000\n").encode() + body,
        "big_endian.ply": header.replace("binary_little_endian", "binary_big_endian").encode() + body,
        "missing_rotation.ply": header.replace("property float rot_3\n", "").encode() + body[: (row - 4) * N],
        "not_a_ply.ply": b"solid cube\nfacet normal 0 0 1\nendsolid\n",
        "empty.ply": b"",
    }
    nan = bytearray(body)
    arr = np.frombuffer(nan, dtype="<f4").reshape(N, len(props))
    arr = arr.copy()
    arr[7, props.index("opacity")] = np.nan
    files["nan_opacity.ply"] = header.encode() + arr.tobytes()
    inf = arr.copy()
    inf[7, props.index("opacity")] = 0.0
    inf[3, props.index("x")] = np.inf
    files["inf_position.ply"] = header.encode() + inf.tobytes()
    for name, data in files.items():
        (HERE / name).write_bytes(data)
    print(f"wrote {len(files)} files to {HERE}")


if __name__ == "__main__":
    main()
