# Issue 19's selection-scheme check at CPU scale (libero_object, 1 shot, one seed, one round), on
# cpu-evolve's harvest: k = 8 of about 12 successes per task (12 rollouts per task per model, base on
# the default scenes, EMA under E_aug). The rows share everything up to the selection; `ascending`
# (the default, the paper's choice) is cpu-evolve's `seil` row. The paper's gaps between schemes are
# 0.5-1.9 points, far below what 100 paired episodes resolve (about 11 points): a check that the
# machinery keeps different episodes, not a ranking.
base: ../cpu-scale.yaml
suites: [libero_object]
shots: [1]
seeds: [0]
run:
  evolution: {rounds: 1}
  rollout: {per_model: 12, mix: base-default-ema-eaug}
  selection: {k: 8}
rows:
  uniform: {selection: {scheme: uniform}}
  descending: {selection: {scheme: descending}}
  ascending: {selection: {scheme: ascending}}
  mixed: {selection: {scheme: mixed}}
