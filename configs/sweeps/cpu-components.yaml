# Issue 19's component ablation at CPU scale (libero_object, 1 shot, 3 seeds, one SEIL round): the
# paper's rows (evolve only, + M_aug, + E_aug, both, + selector) on cpu-evolve's harvest (12 rollouts
# per task per model, k = 8 kept when the selector is on; off, every success is kept, as in the
# paper's rows without it). Round 0 is cpu-baseline's `baseline` row and `seil` / `control` are
# cpu-evolve's `seil-finetune` / `control-finetune` rows at round 1: all three are copied through the
# stage index (`rounds` and `grow_pool` are scheduling fields), so only the four middle rows record,
# train and evaluate. Every row's round 1 fine-tunes round 0's weights with seed + 1 on its own pool:
# a row minus `control` is the pool's effect with the weights' lineage and the training seed held
# equal (results/README.md, issue 19).
# Retraining: fine-tuned (policy.retrain: finetune, round 1 starts from round 0's base and EMA weights),
# by the rule written in results/README.md before seeds 1-2 landed: fine-tuned minus from scratch,
# SEIL round 2 official over 3 seeds, +6.7 [-0.7, +14.0] includes 0, so the default clause (fine-tuning:
# its control moved less from round 0, so a row's difference is the pool's more than the training seed's).
base: ../cpu-scale.yaml
suites: [libero_object]
shots: [1]
seeds: [0, 1, 2]
run:
  evolution: {rounds: 1}
  rollout: {per_model: 12}
  selection: {k: 8}
  policy: {retrain: finetune}
rows:
  control: {evolution: {grow_pool: false}, rollout: {mix: base-default-ema-eaug}}
  evolve: {rollout: {maug: false, eaug: false}, selector: {enabled: false}}
  evolve-maug: {rollout: {maug: true, eaug: false}, selector: {enabled: false}}
  evolve-eaug: {rollout: {maug: false, eaug: true}, selector: {enabled: false}}
  evolve-maug-eaug: {rollout: {mix: base-default-ema-eaug}, selector: {enabled: false}}
  seil: {rollout: {mix: base-default-ema-eaug}}
