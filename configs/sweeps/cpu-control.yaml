# The control for Table I's SEIL > baseline (not in the paper): every round trains from scratch with
# the seed seed + round, so round 1 differs from round 0 in its pool and in its training seed. The
# `control` row keeps the pool (grow_pool: false: round 1 retrains round 0's pool with seed + 1);
# `seil` is cpu-table1.yaml's run (same config: its stages are copied through the stage index).
# `seil report` pairs them by seed: "SEIL > control". libero_spatial, where SEIL > baseline agreed.
# `seil sweep --config configs/sweeps/cpu-control.yaml`.
base: ../cpu-scale.yaml
suites: [libero_spatial]
shots: [1, 2]
seeds: [0, 1, 2]
rows:
  seil: {}
  control: {evolution: {grow_pool: false}}
