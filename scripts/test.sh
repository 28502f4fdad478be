#!/usr/bin/env bash
# Set everything up, then run the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# Lint, format and types first (seconds), then the suite; pytest's arguments pass through (-m "not slow").
.venv/bin/ruff check farmcoat tests benchmarks docs scripts scenes
.venv/bin/ruff format --check --quiet farmcoat tests benchmarks docs scripts scenes
.venv/bin/mypy
exec .venv/bin/python -m pytest "$@"
