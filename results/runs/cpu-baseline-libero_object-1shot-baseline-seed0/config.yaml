suite: libero_object
tasks: null
obs: state
horizon: 300
sim: fast
seed: 0
workers: 2
demos:
  shots: 1
  store: null
  starts: sampled
policy:
  preset: cpu
  train_steps: 2000
  ema_decay: 0.999
evolution:
  rounds: 0
  patience: 2
  grow_pool: true
rollout:
  per_model: 4
  eaug: true
  eaug_magnitude: 0.03
  maug: true
  starts: sampled
selector:
  enabled: true
  variant: image
  epochs: 30
selection:
  k: 4
  scheme: ascending
eval:
  episodes: 10
  eaug_magnitude: 0.03
