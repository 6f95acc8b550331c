# The paper's setting (Table I, SEIL rows): BAKU on LIBERO, rgb observations, for a GPU machine.
# Change suite/shots per table cell (the sweep configs of issue 7 do that).
suite: libero_10
obs: rgb
seed: 0
workers: 8
demos:
  shots: 8
policy:
  preset: paper
evolution:
  rounds: 5
  patience: 2
rollout:
  per_model: 25
  eaug: true
  eaug_magnitude: 0.03
  maug: true
selector:
  enabled: true
  variant: image
  epochs: 80
selection:
  k: 15
  scheme: ascending
eval:
  episodes: 50
