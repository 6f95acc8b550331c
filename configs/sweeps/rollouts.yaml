# The paper's rollouts-per-round ablation (E_aug on the base model, every success kept). For a GPU.
base: ../paper.yaml
suites: [libero_10]
shots: [8]
seeds: [0, 1, 2]
rows:
  rollouts-10: ../ablation/rollouts-10.yaml
  rollouts-20: ../ablation/rollouts-20.yaml
  rollouts-50: ../ablation/rollouts-50.yaml
  rollouts-100: ../ablation/rollouts-100.yaml
