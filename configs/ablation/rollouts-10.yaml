# Table III (rollouts per round): E_aug on the base model, every success kept (no selector).
extends: ../paper.yaml
evolution:
  patience: 5
rollout:
  per_model: 10
  maug: false
  eaug: true
selector:
  enabled: false
