# The paper's selector-input ablation: first frame + actions (image) vs actions only (sequence). For a GPU.
base: ../paper.yaml
suites: [libero_10]
shots: [8]
seeds: [0, 1, 2]
rows:
  image: ../ablation/selector-image.yaml
  sequence: ../ablation/selector-sequence.yaml
