# libero_goal at CPU scale, as cpu-table1.yaml: 1 and 2 shots, 3 seeds, baseline (round 0) vs SEIL
# (round 1), on the 8 tasks with a reliable scripted expert (tasks 3 and 5 have none yet: README,
# "Scripted experts"). `seil sweep --config configs/sweeps/cpu-goal.yaml`.
base: ../cpu-scale.yaml
suites: [libero_goal]
shots: [1, 2]
seeds: [0, 1, 2]
run: {tasks: [0, 1, 2, 4, 6, 7, 8, 9]}
rows:
  seil: {}
