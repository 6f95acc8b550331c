# Issue 19's rollouts-per-round ablation at CPU scale (libero_object, 1 shot, 3 seeds, one round):
# the paper's setting (the base model under E_aug, every success kept) at two sizes, 12 and 48
# rollouts per task. `rollouts-12` is cpu-components' `evolve-eaug` row (copied through the stage
# index); `rollouts-48` records 4x as many (about 480 episodes a round).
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
  rollout: {maug: false, eaug: true}
  selector: {enabled: false}
  selection: {k: 8}
  policy: {retrain: finetune}
rows:
  rollouts-12: {rollout: {per_model: 12}}
  rollouts-48: {rollout: {per_model: 48}}
