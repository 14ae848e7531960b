#!/usr/bin/env bash
# One idempotent set-up for bodyfuse on a fresh Debian machine (run as root or with sudo):
#  - system packages: OpenCV 4.6 dev files and libclang (the opencv crate generates bindings with clang)
#  - ONNX Runtime shared library from the PyPI wheel into .ort/ (found by the binary at run time)
#  - the Rerun viewer/CLI from the PyPI rerun-sdk wheel into .py/ (used to inspect/verify .rrd files)
#  - the tests' dev-only ROS 2 tools (tools/ros2_fixture.py's mcap-ros2-support, eclipse-zenoh) into .pydev/
# Re-running it skips whatever is already there.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"
# shellcheck disable=SC1091
source tools/versions.env

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi

need_apt=()
for pkg in libopencv-dev clang libclang-dev pkg-config; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
done
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: installing ${need_apt[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need_apt[@]}" >/dev/null
fi

PY="${PYTHON:-python3}"
if ! ls .ort/onnxruntime/capi/libonnxruntime.so.* >/dev/null 2>&1; then
  echo "setup: installing onnxruntime==${ONNXRUNTIME_VERSION} (shared library only) into .ort/"
  "$PY" -m pip install -q --disable-pip-version-check --no-deps --target .ort "onnxruntime==${ONNXRUNTIME_VERSION}"
fi
if [ ! -x .py/rerun_sdk/rerun_cli/rerun ]; then
  echo "setup: installing rerun-sdk==${RERUN_SDK_VERSION} (viewer/CLI) into .py/"
  "$PY" -m pip install -q --disable-pip-version-check --no-deps --target .py "rerun-sdk==${RERUN_SDK_VERSION}"
fi
if ! [ -d .pydev/mcap_ros2 ] || ! [ -d .pydev/zenoh ] || ! [ -d .pydev/PIL ] || ! [ -d .pydev/yaml ]; then
  echo "setup: installing the tests' ROS 2 tools (mcap-ros2-support, eclipse-zenoh, pillow, pyyaml) into .pydev/"
  "$PY" -m pip install -q --disable-pip-version-check --target .pydev \
    "mcap==${MCAP_VERSION}" "mcap-ros2-support==${MCAP_ROS2_VERSION}" "eclipse-zenoh==${EZENOH_VERSION}" \
    "pillow==${PILLOW_VERSION}" "pyyaml==${PYYAML_VERSION}"
fi
echo "setup: ok ($(ls .ort/onnxruntime/capi/libonnxruntime.so.* | head -n1))"
