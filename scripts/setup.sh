#!/usr/bin/env bash
# Creates .venv in the repository and installs normalstitch into it (editable).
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
touch "$VENV/.installed"
"$VENV/bin/python" -c "import torch, normalstitch; print('normalstitch ready: torch', torch.__version__)"
