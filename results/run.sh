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

committed() {  # committed SWEEP SEED [SUITE [SHOTS [ROW...]]]: every run the step selects is in results/, finished
  .venv/bin/python -c 'import sys; from flows.sweep import committed
name, seed = sys.argv[1], int(sys.argv[2])
suites = sys.argv[3:4] or None
shots = [int(n) for n in sys.argv[4:5]] or None
rows = sys.argv[5:] or None
sys.exit(0 if committed(f"configs/sweeps/{name}.yaml", seeds=[seed], suites=suites, shots=shots, rows=rows) else 1)' "$@"
}

step() {  # step SWEEP SEED [SUITE [SHOTS [ROW...]]] (no ROW: all of the sweep's rows)
  if committed "$@"; then echo "[run.sh] $*: committed in results/, skipped"; return; fi
  local rows=() row
  for row in "${@:5}"; do rows+=(--row "$row"); done
  # a failed run is listed in the sweep's record, not fatal
  .venv/bin/seil sweep --config "configs/sweeps/$1.yaml" --done-in results --seed "$2" ${3:+--suite "$3"} ${4:+--shots "$4"} "${rows[@]}" || true
  collect "$1"
  .venv/bin/seil report "results/sweeps/$1" > /dev/null
}

# `bash results/run.sh step SWEEP SEED [SUITE [SHOTS [ROW...]]]` runs that one step of the list below
# (resumable as the whole list is); `bash results/run.sh` runs the list in order.
if [[ "${1:-}" == step ]]; then
  shift
  step "$@"
  exit
fi

# Issue 18's protocol: demos and rollouts from fresh placements (the arm with LIBERO's initialisation
# noise, as in the official states: envs/placements.py ARM_NOISE), evaluation on official states 0-9
# (10 episodes per task and view). The records made before that fix are in
# results/archive/nominal-arm/ (its README says why), those of the old protocol (demos from evaluation
# states) in results/archive/old-protocol/. A step is one seed of one sweep at one suite and shot
# count; a step whose runs are all committed in results/, finished by the current stage code, is
# skipped (artifacts/ is a cache; a fresh clone has none).
#
# First libero_object seed by seed: its 1-shot baseline cell (cpu-baseline: both rows, ~12 min on a
# quiet 2-core machine) and issue 19's comparison for that seed (configs/sweeps/cpu-evolve.yaml:
# baseline = round 0, copied from that cpu-baseline run through the stage index, vs SEIL at rounds 1
# and 2 vs the control, each from scratch and fine-tuned; ~70 min a seed), so the evolution's
# evidence lands a seed at a time.
for seed in 0 1 2; do
  step cpu-baseline "$seed" libero_object 1
  step cpu-evolve "$seed" libero_object 1
done
# Seeds 3-6 of libero_object's `seil` and `control` rows (from scratch; round 0 is computed in the
# `seil` run and copied into the `control` one): three seeds leave t(0.975, 2) = 4.30 on the seeds'
# spread, five t(0.975, 4) = 2.78, seven 2.45 (results/README.md, "The protocol"); ~30 min a seed.
for seed in 3 4 5 6; do step cpu-evolve "$seed" libero_object 1 seil control; done

# libero_spatial's baseline cells (1 and 2 shots, ~18 min a step), then issue 19's comparison on
# libero_spatial at 2 shots: at 1 shot its round-0 policies harvested about 0.5 successes per task
# per round before the fix (configs/sweeps/cpu-evolve.yaml).
for shots in 1 2; do
  for seed in 0 1 2; do step cpu-baseline "$seed" libero_spatial "$shots"; done
done
for seed in 0 1 2; do step cpu-evolve "$seed" libero_spatial 2; done

# Issue 20's evidence on those checkpoints: the robustness view (LIBERO-PRO variants) at round 0 and
# the last round of cpu-evolve's SEIL runs; only the evaluate-robustness stages run, the rest is
# copied from the cpu-evolve runs (configs/sweeps/cpu-evolve-robustness.yaml: ~27 min a libero_object
# seed, ~17 a libero_spatial one).
for seed in 0 1 2; do step cpu-evolve-robustness "$seed" libero_object 1; done
for seed in 0 1 2; do step cpu-evolve-robustness "$seed" libero_spatial 2; done

for seed in 0 1 2; do step cpu-baseline "$seed" libero_object 2; done

# Issue 19's ablations on libero_object at 1 shot, one round each, on cpu-evolve's harvest; round 0,
# `seil` and `control` are copied from cpu-baseline / cpu-evolve through the stage index. The
# component rows (~8 min a row a seed), the rollouts-per-round sizes 12 and 48 (`rollouts-12` is the
# `evolve-eaug` row; `rollouts-48` ~15 min a seed), the four selection schemes at seed 0 (~5 min a row).
for seed in 0 1 2; do
  step cpu-components "$seed" libero_object 1
  step cpu-rollouts "$seed" libero_object 1
done
step cpu-schemes 0 libero_object 1
