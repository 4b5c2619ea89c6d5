#!/usr/bin/env bash
# Create .venv and install the project with its pinned CPU PyTorch. Idempotent: re-runs only when
# pyproject.toml or this script changed. Usage: source-free, `bash scripts/setup.sh`.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
TORCH_PIN="torch==2.13.0"  # the CPU build; an unpinned torch pulls a multi-GB CUDA build
stamp=".venv/.installed-$(cat pyproject.toml scripts/setup.sh | sha256sum | cut -c1-16)"
if [ -f "$stamp" ]; then exit 0; fi
echo "setting up .venv (first run takes a minute or two)..." >&2
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q "$TORCH_PIN"
.venv/bin/python -m pip install -q -e ".[dev]"
rm -f .venv/.installed-*
touch "$stamp"
