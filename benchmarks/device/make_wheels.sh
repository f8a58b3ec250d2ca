#!/usr/bin/env bash
# Build the wheel folder that `benchmarks/device/run_suite.sh` installs on the bare GPU machine (Python 3.12, x86-64).
# The device image already has torch (CUDA), numba, scipy, transformers, onnx, onnxruntime, opencv, pyyaml, rich,
# jaxtyping, ninja; it lacks these. ~16 MB in all, well inside a call's 64 MiB. The folder is ignored by git (/.whl/).
#
#   bash benchmarks/device/make_wheels.sh [.whl]
set -euo pipefail
dest=${1:-.whl}
mkdir -p "$dest"
plat=(--platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64)
dl() { python3 -m pip download --no-deps --only-binary=:all: --python-version 3.12 --implementation cp "${plat[@]}" -d "$dest" "$@"; }
dl gsplat==1.5.3                         # compiles its CUDA code on first use (TORCH_CUDA_ARCH_LIST=9.0)
dl omegaconf==2.3.0                      # camera/render/scene yaml -> dataclasses, as Hydra does
python3 -m pip wheel --no-deps -w "$dest" antlr4-python3-runtime==4.9.3   # omegaconf's parser; sdist only on PyPI
dl zarr==3.1.6 numcodecs==0.16.6 donfig==0.8.1.post1 google-crc32c==1.9.1  # the dataset store (training section)
ls -la "$dest"
