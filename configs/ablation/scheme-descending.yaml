# Table IV (selection scheme): 20 selected per task from 50 base + EMA rollouts.
extends: ../paper.yaml
rollout:
  per_model: 50
selection:
  k: 20
  scheme: descending
