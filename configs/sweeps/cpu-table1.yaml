# Table I at CPU scale: libero_object and libero_spatial, 1 and 2 shots, 3 seeds, baseline
# (round 0) vs SEIL (round 1). `seil sweep --config configs/sweeps/cpu-table1.yaml`.
base: ../cpu-scale.yaml
suites: [libero_object, libero_spatial]
shots: [1, 2]
seeds: [0, 1, 2]
rows:
  seil: {}
