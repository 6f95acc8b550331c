# The component ablation at CPU scale (libero_object, 1 shot): the paper's rows, one SEIL round.
# The rows share the expert demos, the selector and round 0 (copied through the stage index), and
# rows with the same rollout settings share the rollouts.
base: ../cpu-scale.yaml
suites: [libero_object]
shots: [1]
seeds: [0]
rows:
  baseline: {evolution: {rounds: 0}}
  evolve: {rollout: {maug: false, eaug: false}, selector: {enabled: false}}
  evolve-maug: {rollout: {maug: true, eaug: false}, selector: {enabled: false}}
  evolve-eaug: {rollout: {maug: false, eaug: true}, selector: {enabled: false}}
  evolve-maug-eaug: {rollout: {maug: true, eaug: true}, selector: {enabled: false}}
  seil: {rollout: {maug: true, eaug: true}, selector: {enabled: true}}
