# Issue 18's evidence: Table I's baseline cells (round 0) under the held-out protocol, and how much
# the old protocol inflated them. Both rows evaluate on the same official initial states 0-9 of every
# task (10 episodes per task and view, base and EMA models), with the same seeds, so they are paired
# episode by episode:
#   baseline           demos from fresh placements chosen by the seed (never an evaluation state)
#   baseline-official  demos from official states 0..N-1 (the old protocol: evaluation states 0..N-1
#                      are the demos' own scenes); official view only: the inflation is measured
#                      there, and the perturbed view's cost (offset resets, longer failures) is spared
# `seil sweep --config configs/sweeps/cpu-baseline.yaml`; results/run.sh runs it seed by seed.
base: ../cpu-scale.yaml
suites: [libero_object, libero_spatial]
shots: [1, 2]
seeds: [0, 1, 2]
rows:
  baseline: {evolution: {rounds: 0}}
  baseline-official: {evolution: {rounds: 0}, demos: {starts: official}, eval: {eaug_magnitude: 0}}
