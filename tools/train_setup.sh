#!/usr/bin/env bash
# Dev-only: a Python environment in .pytrain/ for tools/finetune_bodypix.py (PyTorch, onnx,
# ONNX Runtime, numpy, pillow, pyyaml from PyPI). Neither the product nor its tests need it.
# PyPI's Linux torch wheel brings its CUDA libraries (about 5 GB installed); the tool runs on the CPU.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
# shellcheck source=versions.env
source tools/versions.env
PY="${PYTHON:-python3}"
if ! [ -x .pytrain/bin/python ]; then
  "$PY" -m venv .pytrain
fi
.pytrain/bin/python -m pip install -q --disable-pip-version-check \
  "torch==${TORCH_VERSION}" "onnx==${ONNX_VERSION}" "onnxruntime==${ONNXRUNTIME_VERSION}" \
  "numpy==${NUMPY_VERSION}" "pillow==${PILLOW_VERSION}" "pyyaml==${PYYAML_VERSION}"
echo "train_setup: .pytrain/bin/python tools/finetune_bodypix.py --help"
