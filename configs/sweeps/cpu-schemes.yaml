# The selection-scheme ablation at CPU scale (libero_object, 1 shot): k = 2 of the 8 rollouts per
# task by selector confidence, so the schemes keep different episodes (with k = 4 every success is
# kept whatever the order). The rows share everything up to the selection.
base: ../cpu-scale.yaml
suites: [libero_object]
shots: [1]
seeds: [0]
run: {selection: {k: 2}}
rows:
  uniform: {selection: {scheme: uniform}}
  descending: {selection: {scheme: descending}}
  ascending: {selection: {scheme: ascending}}
  mixed: {selection: {scheme: mixed}}
