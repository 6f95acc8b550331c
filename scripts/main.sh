#!/usr/bin/env bash
# First README command: set up (if needed) and run the main job.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
source scripts/env.sh
exec .venv/bin/seil main "$@"
