# Table IV (selection scheme): 20 selected per task from 50 base + EMA rollouts.
extends: ../paper.yaml
rollouts_per_model: 50
k: 20
scheme: descending
