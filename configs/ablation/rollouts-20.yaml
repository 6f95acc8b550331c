# Table III (rollouts per round): E_aug on the base model, every success kept (no selector).
extends: ../paper.yaml
rollouts_per_model: 20
maug: false
eaug: true
use_selector: false
patience: 5
