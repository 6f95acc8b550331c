# The control for libero_goal's SEIL > baseline, as cpu-control.yaml is for libero_spatial: the
# `control` row retrains round 0's pool with seed + 1 (grow_pool: false); `seil` is cpu-goal.yaml's
# run (same config: its stages are copied through the stage index). On the 8 tasks with experts.
# `seil sweep --config configs/sweeps/cpu-control-goal.yaml`.
base: ../cpu-scale.yaml
suites: [libero_goal]
shots: [1, 2]
seeds: [0, 1, 2]
run: {tasks: [0, 1, 2, 4, 6, 7, 8, 9]}
rows:
  seil: {}
  control: {evolution: {grow_pool: false}}
