#!/usr/bin/env bash
# Create the virtual environment and install gtg-data with its dev extra.
# torch is installed first, pinned to 2.13.0: on these machines that is the CPU build on disk, while an
# unpinned torch would pull a multi-GB CUDA build. open3d needs the system library libusb-1.0.
set -euo pipefail
PYTHON=${PYTHON:-python3}
VENV=${VENV:-.venv}
TORCH_VERSION=${TORCH_VERSION:-2.13.0}

if [ ! -x "$VENV/bin/python" ]; then
  "$PYTHON" -m venv "$VENV"
fi
PIP="$VENV/bin/python -m pip"
$PIP install -q --upgrade pip
if ! "$VENV/bin/python" -c "import torch" 2>/dev/null; then
  $PIP install -q "torch==${TORCH_VERSION}"
fi
$PIP install -q -e ".[dev]"

# open3d's CPU wheel links against libusb-1.0; install it from the system packages when missing.
if ! "$VENV/bin/python" -c "import open3d" 2>/dev/null; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
    echo "open3d cannot load: installing libusb-1.0-0 with apt-get" >&2
    apt-get update -qq && apt-get install -y -qq libusb-1.0-0 >/dev/null
  else
    echo "open3d cannot be imported; install the system package libusb-1.0-0 (apt-get install libusb-1.0-0)" >&2
  fi
  "$VENV/bin/python" -c "import open3d" || { echo "open3d still fails to import" >&2; exit 1; }
fi
