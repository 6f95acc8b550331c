# The paper's Table I: every suite x 1/2/4/8 shots, baseline (round 0) vs SEIL (last round), for a GPU.
# `seil sweep --config configs/sweeps/table1.yaml`, then `seil report artifacts/sweeps/table1`.
base: ../paper.yaml
suites: [libero_spatial, libero_object, libero_goal, libero_10]
shots: [1, 2, 4, 8]
seeds: [0, 1, 2]
rows:
  seil: {}
