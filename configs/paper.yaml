# The paper's setting (Table I, SEIL rows): BAKU on LIBERO, rgb observations, for a GPU machine.
# Change suite/shots per table cell (the sweep configs of issue 7 do that).
suite: libero_10
shots: 8
obs: rgb
preset: paper
rounds: 5
patience: 2
rollouts_per_model: 25
k: 15
scheme: ascending
eaug: true
eaug_magnitude: 0.03
maug: true
use_selector: true
selector_variant: image
selector_epochs: 80
eval_episodes: 50
seed: 0
workers: 8
