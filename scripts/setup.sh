#!/usr/bin/env bash
# Creates .venv in the repository and installs normalstitch into it (editable), with
# Open3D (and its system library, as root on Debian/Ubuntu) where the machine allows.
# CPU by default: the CPU build of torch is installed *first*, so that resolving the
# package's own `torch>=...` requirement never pulls a multi-GB CUDA wheel.
#   TORCH_SPEC    torch requirement to install first (default: torch==2.13.0, a CPU wheel here)
#   TORCH_INDEX   extra index for torch, e.g. https://download.pytorch.org/whl/cu124 for GPU users
#   PYTHON        interpreter to build the venv with (default: python3)
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
VENV=${VENV:-.venv}
TORCH_SPEC=${TORCH_SPEC:-torch==2.13.0}
if [ ! -x "$VENV/bin/python" ]; then
  "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet --upgrade pip
if ! "$VENV/bin/python" -c "import torch" 2>/dev/null; then
  if [ -n "${TORCH_INDEX:-}" ]; then
    "$VENV/bin/python" -m pip install --quiet "$TORCH_SPEC" --extra-index-url "$TORCH_INDEX"
  else
    "$VENV/bin/python" -m pip install --quiet "$TORCH_SPEC"
  fi
fi
"$VENV/bin/python" -m pip install --quiet -e ".[dev]"
# Optional Open3D (the `open3d` extra: its tests and the orientation benchmark's comparison
# run against the real package where it installs). Its Linux wheel needs libusb-1.0, which
# minimal Debian/Ubuntu images lack: as root with apt, install it. Neither step may fail the
# set-up (offline, no apt, no wheel for this Python): one line says what is missing.
if ! "$VENV/bin/python" -c "import open3d" >/dev/null 2>&1; then
  if [ "$(uname -s)" = Linux ] && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null \
      && command -v dpkg >/dev/null && ! dpkg -s libusb-1.0-0 >/dev/null 2>&1; then
    if ! { apt-get update -qq && DEBIAN_FRONTEND=noninteractive \
        apt-get install -y -qq --no-install-recommends libusb-1.0-0; } >/dev/null 2>&1; then
      echo "setup: could not apt-get install libusb-1.0-0 (offline?); open3d may not import"
    fi
  fi
  if ! "$VENV/bin/python" -m pip install --quiet -e ".[open3d]" >/dev/null 2>&1; then
    echo "setup: no open3d wheel installed for this Python/platform; its tests will skip"
  elif ! "$VENV/bin/python" -c "import open3d" >/dev/null 2>&1; then
    echo "setup: open3d installed but does not import (libusb-1.0 missing?); its tests will skip"
  fi
fi
touch "$VENV/.installed"
"$VENV/bin/python" -c "import torch, normalstitch; print('normalstitch ready: torch', torch.__version__)"
