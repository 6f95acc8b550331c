# The README's main job: a small SEIL evolution that finishes within ~15 minutes on a 2-core CPU
# (round 0 = the 1-shot baseline, round 1 = one SEIL round; every round costs ~5-8 minutes here).
# 4 libero_object tasks, 1 scripted demo each, state observations, the cpu preset.
suite: libero_object
tasks: [0, 1, 2, 3]
obs: state
# OpenVLA's libero_object limit is 280 steps; the scripted demos take ~150-250. The paper-protocol
# configs keep LIBERO's 600.
horizon: 300
seed: 0
workers: 2
demos:
  shots: 1
policy:
  preset: cpu
  train_steps: 2000
evolution:
  rounds: 1
  patience: 2
rollout:
  per_model: 6
  eaug: true
  eaug_magnitude: 0.03
  maug: true
selector:
  enabled: true
  variant: image
  epochs: 30
selection:
  k: 5
  scheme: ascending
eval:
  episodes: 6
