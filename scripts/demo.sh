#!/usr/bin/env bash
# Set up the environment if needed, then run the main job on the default vehicle. Usage: scripts/demo.sh [options]
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
exec .venv/bin/run_demo "$@"
