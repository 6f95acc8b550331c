suite: libero_object
tasks: null
obs: state
horizon: 300
sim: fast
seed: 5
workers: 2
demos:
  shots: 1
  store: null
  starts: sampled
policy:
  preset: cpu
  train_steps: 2000
  steps_per_episode: null
  max_train_steps: null
  retrain: scratch
  ema_decay: null
  ema_warmup: null
evolution:
  rounds: 2
  patience: 2
  grow_pool: true
rollout:
  per_model: 12
  eaug: true
  eaug_magnitude: 0.03
  maug: true
  mix: base-default-ema-eaug
  eaug_first_round: true
  starts: sampled
selector:
  enabled: true
  variant: image
  epochs: 30
  holdout_per_task: 0
  pretrained_path: null
selection:
  k: 8
  scheme: ascending
eval:
  episodes: 10
  eaug_magnitude: 0.03
robustness:
  variants: []
  episodes: 10
  rounds: every
