#!/usr/bin/env bash
# First README command: set up (if needed) and run the main job, a small SEIL evolution
# (configs/demo.yaml: 4 libero_object tasks, 1 scripted demo each, cpu preset, round 0 + one SEIL round).
# Extra arguments go to `seil evolve` (e.g. --name myrun). Re-running resumes from cached stages.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
source scripts/env.sh
exec .venv/bin/seil evolve --config configs/demo.yaml "$@"
