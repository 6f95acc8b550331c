# The README's main job: a small SEIL evolution that finishes within ~15 minutes on a 2-core CPU
# (round 0 = the 1-shot baseline, round 1 = one SEIL round; every round costs ~5-8 minutes here).
# 4 libero_object tasks, 1 scripted demo each, state observations, the cpu preset.
suite: libero_object
tasks: [0, 1, 2, 3]
shots: 1
obs: state
preset: cpu
train_steps: 2000
rounds: 1
patience: 2
rollouts_per_model: 6
k: 5
scheme: ascending
eaug: true
eaug_magnitude: 0.03
maug: true
use_selector: true
selector_variant: image
selector_epochs: 30
eval_episodes: 6
# OpenVLA's libero_object limit is 280 steps; the scripted demos take ~150-250. The paper-protocol
# configs keep LIBERO's 600.
horizon: 300
seed: 0
workers: 2
