# The README's main job: a small SEIL evolution that finishes within ~15 minutes on a 2-core CPU.
# 4 libero_object tasks, 1 scripted demo each, state observations, the cpu preset.
suite: libero_object
tasks: [0, 1, 2, 3]
shots: 1
obs: state
preset: cpu
train_steps: 2000
rounds: 2
patience: 2
rollouts_per_model: 5
k: 4
scheme: ascending
eaug: true
eaug_magnitude: 0.03
maug: true
use_selector: true
selector_variant: image
selector_epochs: 30
eval_episodes: 8
# OpenVLA's libero_object limit is 280 steps; the scripted demos take ~150-250. The paper-protocol
# configs keep LIBERO's 600.
horizon: 300
seed: 0
workers: 2
