# The paper's selection-scheme ablation (k = 20 per task from 50 base + EMA rollouts). For a GPU.
base: ../paper.yaml
suites: [libero_10]
shots: [8]
seeds: [0, 1, 2]
rows:
  uniform: ../ablation/scheme-uniform.yaml
  descending: ../ablation/scheme-descending.yaml
  ascending: ../ablation/scheme-ascending.yaml
  mixed: ../ablation/scheme-mixed.yaml
