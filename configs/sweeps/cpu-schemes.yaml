# Issue 19's selection-scheme check at CPU scale (libero_object, 1 shot, one seed, one round), on
# cpu-evolve's harvest: k = 8 of about 12 successes per task (12 rollouts per task per model, base on
# the default scenes, EMA under E_aug). The rows share everything up to the selection; `ascending`
# (the default, the paper's choice) is cpu-evolve's `seil-finetune` row at round 1. The paper's gaps between schemes are
# 0.5-1.9 points, far below what 100 paired episodes resolve (about 11 points): a check that the
# machinery keeps different episodes, not a ranking.
# Retraining: fine-tuned (policy.retrain: finetune, round 1 starts from round 0's base and EMA weights),
# by the rule written in results/README.md before seeds 1-2 landed: fine-tuned minus from scratch,
# SEIL round 2 official over 3 seeds, +6.7 [-0.7, +14.0] includes 0, so the default clause (fine-tuning:
# its control moved less from round 0, so a row's difference is the pool's more than the training seed's).
base: ../cpu-scale.yaml
suites: [libero_object]
shots: [1]
seeds: [0]
run:
  evolution: {rounds: 1}
  rollout: {per_model: 12, mix: base-default-ema-eaug}
  selection: {k: 8}
  policy: {retrain: finetune}
rows:
  uniform: {selection: {scheme: uniform}}
  descending: {selection: {scheme: descending}}
  ascending: {selection: {scheme: ascending}}
  mixed: {selection: {scheme: mixed}}
