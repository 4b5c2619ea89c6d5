#!/usr/bin/env bash
# The main job: set everything up, then run `sagail demo` on the embedded defaults.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/sagail demo "$@"
