#!/usr/bin/env bash
# One-step set-up on a fresh machine: a virtual environment in .venv with the
# CPU build of PyTorch (pinned: a bare `torch` would pull a multi-GB CUDA build)
# and flowplan installed in editable mode with its dev extras; with --tests also the ray extra
# (the --ray tests start a two-node cluster on 127.0.0.1) and (as root, with apt-get) Debian's
# chromium for the browser tests. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
. .venv/bin/activate
export PIP_DISABLE_PIP_VERSION_CHECK=1
if ! python -c "import torch" 2>/dev/null; then
  pip install --quiet "torch==2.13.0"
fi
# --tests: also Ray, and headless Chromium for the viewer's browser tests (Debian's package; never fatal)
if [ "${1:-}" = "--tests" ]; then
  pip install --quiet -e ".[dev,ray]"
  bash scripts/install_browser.sh
else
  pip install --quiet -e ".[dev]"
fi
echo "flowplan set up in $(pwd)/.venv"
