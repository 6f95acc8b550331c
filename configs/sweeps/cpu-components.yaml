# The component ablation at CPU scale (libero_object, 1 shot): the paper's rows, one SEIL round.
# The rows share the expert demos, the selector and round 0 (copied through the stage index), and
# rows with the same rollout settings share the rollouts.
base: ../cpu-scale.yaml
suites: [libero_object]
shots: [1]
seeds: [0]
rows:
  baseline: {rounds: 0}
  evolve: {maug: false, eaug: false, use_selector: false}
  evolve-maug: {maug: true, eaug: false, use_selector: false}
  evolve-eaug: {maug: false, eaug: true, use_selector: false}
  evolve-maug-eaug: {maug: true, eaug: true, use_selector: false}
  seil: {maug: true, eaug: true, use_selector: true}
