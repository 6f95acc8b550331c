# Issue 19's main comparison at CPU scale: baseline (round 0) vs SEIL at rounds 1 and 2 vs the
# control, 3 seeds (7 for libero_object 1 shot, rows seil and control), on the held-out protocol
# (configs/cpu-scale.yaml): libero_object at 1 shot;
# libero_spatial at 2 (results/run.sh selects those steps), because its 1-shot round-0 policies succeed
# 2.3% [1.1, 4.7] of the time (n=300), about 0.5 successes per task per round of 24 rollouts; the
# 2-shot ones 11.3% [8.2, 15.4], about 2.5 (results/README.md). The sweep lists the
# other two cells (libero_object 2 shots, libero_spatial 1) and run.sh leaves them. The harvest is
# sized so that k binds on libero_object: 12 rollouts per task per model, the paper's best mix
# (the base model on the default scenes, the EMA model under E_aug: P1+P2+P5), 24 per task per
# round, of which about 10 succeed at round 0's rates (official view ~60%, perturbed ~25-30%), 8
# kept. Every round trains the preset's 2000 steps: a policy section that scales them
# (steps_per_episode) is in round 0's key too, and round 0 must be cpu-baseline's `baseline` row
# (same demos, policy and evaluation settings: its stages are copied through the stage index, not
# recomputed).
# `control` keeps the pool (grow_pool: false): round r retrains round 0's pool with seed + r, so
# "SEIL > control" pairs the pool's effect with the training seed held equal.
base: ../cpu-scale.yaml
suites: [libero_object, libero_spatial]
shots: [1, 2]
seeds: [0, 1, 2, 3, 4, 5, 6]  # 3-6: libero_object 1 shot, rows seil and control only (results/run.sh)
run:
  evolution: {rounds: 2}
  rollout: {per_model: 12, mix: base-default-ema-eaug}
  selection: {k: 8}
# `seil-finetune` / `control-finetune`: the same two with policy.retrain: finetune (rounds 1.. start from
# the previous round's base and EMA weights), added after seed 0's round 2 fell to 48.0 with a fresh
# training seed; re-trained from round 1's weights on the same pool it scored 68.0
# (results/diagnose_round2.py). `retrain` is in no stage key of round 0 or of the round-0 harvest,
# so these rows copy them from `seil` / `control` and compute rounds 1 and 2 only.
rows:
  seil: {}
  control: {evolution: {grow_pool: false}}
  seil-finetune: {policy: {retrain: finetune}}
  control-finetune: {evolution: {grow_pool: false}, policy: {retrain: finetune}}
