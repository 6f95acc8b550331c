# Issue 20's evidence on issue 19's checkpoints: cpu-evolve's `seil` and `seil-finetune` rows (from
# scratch, and fine-tuned: the recipe issue 19's rule chose) with the robustness view on at their ends
# only (robustness.rounds: ends): round 0 (the baseline, shared) and round 2 (SEIL's last round),
# base and EMA models, each variant's own initial states 0-9 of every task, LIBERO's success check.
# Only the robustness section differs from cpu-evolve's rows, and it is in no other stage's key
# (`rounds` is scheduling, in no key at all): under the same artifact root every other stage is copied
# from the cpu-evolve run through the stage index, and only the evaluate-robustness stages run. Under
# a fresh root (a new clone: artifacts/ is a cache, checkpoints are not committed) the rows are re-made
# too, on that machine (its training draws can differ from the committed runs': results/README.md),
# and their official and perturbed views are recorded beside the robustness view.
# Variants: the four whose scenes the scripted expert solves on (nearly) every task (docs/robustness.md):
# swap and object (both suites), temp_x0.3 and temp_y0.3 (libero_object only; libero_spatial's runs
# record them as skipped, saying why).
# Cost per libero_object seed: 4 variants x 100 episodes x 2 models x 3 checkpoints (round 0, each
# row's round 2) = 2,400 episodes (~40 min at cpu-baseline's ~1 s per episode on both cores);
# libero_spatial at 2 shots, 2 variants: 1,200 episodes (~25 min); under a fresh root, plus the two
# rows (~40 min a libero_object seed).
base: ../cpu-scale.yaml
suites: [libero_object, libero_spatial]
shots: [1, 2]
seeds: [0, 1, 2]
run:
  evolution: {rounds: 2}
  rollout: {per_model: 12, mix: base-default-ema-eaug}
  selection: {k: 8}
  robustness: {variants: [swap, object, temp_x0.3, temp_y0.3], episodes: 10, rounds: ends}
rows:
  seil: {}
  seil-finetune: {policy: {retrain: finetune}}
