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

# libero_object's Table I first, then the schemes and the components (cheap: see below), then
# libero_spatial (a spatial run takes ~2x an object run), then libero_goal, then the controls for
# libero_spatial's and libero_goal's SEIL > baseline (configs/sweeps/cpu-control*.yaml: their
# `seil` runs are cpu-table1's and cpu-goal's, copied), then libero_10 (the long tasks, horizon
# 520: configs/sweeps/cpu-long.yaml): one seed of everything before more seeds. All of it was
# re-made after the cpu preset's cosine lr decay (the records made before it, at a constant lr and
# before the gripper snap, are in results/archive/). The schemes share round 0's recorded rollouts
# with Table I's libero_object 1-shot seed 0, so each row costs one selection, one training and one
# evaluation; the component rows share round 0 and, where their rollout settings match, the
# rollouts. A step whose runs are all committed in results/, finished by the current stage code,
# is skipped (artifacts/ is a cache; a fresh clone has none).
step cpu-table1 0 libero_object
step cpu-table1 1 libero_object
step cpu-table1 2 libero_object
step cpu-schemes 0
step cpu-components 0
step cpu-table1 0 libero_spatial
step cpu-table1 1 libero_spatial
step cpu-table1 2 libero_spatial
step cpu-goal 0
step cpu-goal 1
step cpu-goal 2
step cpu-control 0
step cpu-control 1
step cpu-control 2
step cpu-control-goal 0
step cpu-control-goal 1
step cpu-control-goal 2
step cpu-long 0
