#!/usr/bin/env bash
# Set everything up, then run the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# Lint, format and types first (seconds), then the suite; pytest's arguments pass through (-m "not slow").
.venv/bin/ruff check farmcoat tests benchmarks docs scripts scenes
.venv/bin/ruff format --check --quiet farmcoat tests benchmarks docs scripts scenes
.venv/bin/mypy
# The documentation site (docs/, mkdocs.yml): a broken link, a missing page or a job field the
# reference cannot describe fails here. Built into a throwaway folder, its log shown only when it
# fails (not with --quiet: mkdocs 1.6 then counts no warning, and --strict passes everything).
site=$(mktemp -d)
if ! log=$(NO_MKDOCS_2_WARNING=1 .venv/bin/mkdocs build --strict --site-dir "$site" 2>&1); then
  echo "$log" >&2
  rm -rf "$site"
  exit 1
fi
rm -rf "$site"
exec .venv/bin/python -m pytest "$@"
