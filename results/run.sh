#!/usr/bin/env bash
# The exact commands behind results/: the CPU-scale sweeps in priority order (each step one seed of
# one sweep), then each sweep's records copied here (sweep.json, every run's summary.json, config
# and evaluation JSONs) and its report written from those copies. Every sweep resumes: re-running
# this script skips finished runs (committed or under artifacts/) and finishes the rest. Stages
# that runs share (same config, inputs and code) are computed once under artifacts/ and copied.
#
#   seil report results/sweeps/SWEEP      re-makes a committed report from the committed records
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
source scripts/env.sh

collect() {  # collect SWEEP: its records from artifacts/ into results/ (flows.sweep.collect)
  .venv/bin/python -c 'import sys; from flows.sweep import collect; collect(sys.argv[1])' "$1"
}

committed() {  # committed SWEEP SEED [SUITE]: every run the step selects is in results/, finished
  .venv/bin/python -c 'import sys; from flows.sweep import committed
name, seed, suites = sys.argv[1], int(sys.argv[2]), sys.argv[3:] or None
sys.exit(0 if committed(f"configs/sweeps/{name}.yaml", seeds=[seed], suites=suites) else 1)' "$@"
}

step() {  # step SWEEP SEED [SUITE]
  if committed "$@"; then echo "[run.sh] $*: committed in results/, skipped"; return; fi
  # a failed run is listed in the sweep's record, not fatal
  .venv/bin/seil sweep --config "configs/sweeps/$1.yaml" --seed "$2" ${3:+--suite "$3"} || true
  collect "$1"
  .venv/bin/seil report "results/sweeps/$1" > /dev/null
}

# Issue 18's protocol: demos and rollouts from fresh placements, evaluation on official states 0-9
# (10 episodes per task and view). First Table I's baseline cells (round 0) beside the old protocol's
# (demos from evaluation states), libero_object then libero_spatial, one seed of each at a time. The
# records made under the old protocol are in results/archive/old-protocol/ (their README says why);
# the SEIL rows, the controls and the ablations are re-made under this protocol with the harvesting
# loop (issue 19). A step whose runs are all committed in results/, finished by the current stage
# code, is skipped (artifacts/ is a cache; a fresh clone has none).
step cpu-baseline 0 libero_object
step cpu-baseline 1 libero_object
step cpu-baseline 2 libero_object
step cpu-baseline 0 libero_spatial
step cpu-baseline 1 libero_spatial
step cpu-baseline 2 libero_spatial
