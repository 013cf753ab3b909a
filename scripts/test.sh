#!/usr/bin/env bash
# Set up the environment if needed, lint, then run the whole test suite. Usage: scripts/test.sh [pytest args]
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
.venv/bin/ruff check .  # a lint finding fails the run (set -e), with ruff's report
exec .venv/bin/python -m pytest -q -p no:cacheprovider "$@" test
