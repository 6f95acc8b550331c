# libero_10 (LIBERO-Long) at CPU scale, as cpu-table1.yaml: 1 and 2 shots, baseline (round 0) vs
# SEIL (round 1), on the 8 tasks with a scripted expert (tasks 3 and 9, put something away and close
# it, have none yet: README, "Scripted experts"). `seil sweep --config configs/sweeps/cpu-long.yaml`.
base: ../cpu-scale.yaml
suites: [libero_10]
shots: [1, 2]
seeds: [0, 1, 2]
# The long tasks need more than the other suites' 300 steps: their scripted demos take 137-347 steps
# (mean per task). 520 is OpenVLA's libero_10 limit (LIBERO's own is 600 for every suite).
run: {tasks: [0, 1, 2, 4, 5, 6, 7, 8], horizon: 520}
rows:
  seil: {}
