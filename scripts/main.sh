#!/usr/bin/env bash
# First README command: set up (if needed) and run the main job.
# Until the evolution flow exists (issue 6), the main job is the most complete part that does:
# scripted expert demos for libero_object (1 shot per task) into a trajectory store, then inspect it.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
source scripts/env.sh
out="${SEIL_MAIN_OUT:-artifacts/demos/libero_object-1shot}"
.venv/bin/seil demos --suite libero_object --shots 1 --out "$out" --overwrite "$@"
.venv/bin/seil inspect "$out"
