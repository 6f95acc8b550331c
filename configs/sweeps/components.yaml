# The paper's component ablation (8-shot libero_10, SR after 1 / 4 rounds), one row per file in
# configs/ablation/ (each file's own fields are the row's overrides of paper.yaml). For a GPU.
base: ../paper.yaml
suites: [libero_10]
shots: [8]
seeds: [0, 1, 2]
rows:
  baseline: ../ablation/components-baseline.yaml
  evolve: ../ablation/components-evolve.yaml
  evolve-maug: ../ablation/components-evolve-maug.yaml
  evolve-eaug: ../ablation/components-evolve-eaug.yaml
  evolve-maug-eaug: ../ablation/components-evolve-maug-eaug.yaml
  seil: ../ablation/components-seil.yaml
