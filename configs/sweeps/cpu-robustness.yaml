# Issue 20's evidence: baseline (round 0) and SEIL (round 1) of Table I's 1-shot runs at CPU scale,
# also evaluated on LIBERO-PRO's perturbed suites at every round (base and EMA models, the variant's
# own initial states 0-9 of each task, LIBERO's success check; README "Robustness (LIBERO-PRO)").
# The row differs from cpu-table1's `seil` only in its robustness section, which no other stage's key
# holds: where cpu-table1 ran first under the same artifact root, every other stage is copied from it
# and only the evaluate-robustness stages run.
#   scored for this state policy: swap, object, temp_x0.1/0.3/0.5, temp_y0.1/0.3/0.5 (libero_object;
#     libero_spatial has swap and object only: its run records the temp_* names as skipped, saying so)
#   listed to be skipped with their reasons in the report: lan, task, with_mug
# Cost per libero_object run: 8 variants x 10 tasks x 10 episodes x 2 models x 2 rounds = 3200 episodes.
# `seil sweep --config configs/sweeps/cpu-robustness.yaml`
base: ../cpu-scale.yaml
suites: [libero_object, libero_spatial]
shots: [1]
seeds: [0, 1, 2]
rows:
  seil:
    robustness:
      variants: [swap, object, temp_x0.1, temp_x0.3, temp_x0.5, temp_y0.1, temp_y0.3, temp_y0.5, lan, task, with_mug]
      episodes: 10
