#!/usr/bin/env bash
# Creates the virtual environment and installs the project with its test tools (and the
# sweep, zoo, c3d and docs extras, whose tests and site build run in CI).
# Torch: where a small CPU build of torch is on offer (this workplace keeps torch==2.13.0 on
# local disk), take it first so that the project's `torch>=2.3,<3` is already satisfied
# and pip does not pull a multi-GB CUDA build. Elsewhere the normal resolver decides.
set -euo pipefail
PYTHON=${PYTHON:-python3}
VENV=${VENV:-.venv}
[ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
if ! "$VENV/bin/python" -c "import torch" 2>/dev/null; then
    "$VENV/bin/python" -m pip install -q "torch==2.13.0" \
        || "$VENV/bin/python" -m pip install -q torch --index-url https://download.pytorch.org/whl/cpu \
        || echo "install.sh: no CPU build of torch found; the default torch wheel will be used"
fi
"$VENV/bin/python" -m pip install -q -e ".[dev,sweep,zoo,c3d,docs]"
