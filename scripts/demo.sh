#!/usr/bin/env bash
# Set everything up, then run the demo job on the embedded defaults (no server to start).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/farmcoat run jobs/demo.yaml "$@"
