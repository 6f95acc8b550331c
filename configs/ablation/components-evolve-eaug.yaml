# Table II (components), row 'evolve-eaug': the paper setting with only this changed.
extends: ../paper.yaml
evolution:
  rounds: 4
rollout:
  maug: false
  eaug: true
selector:
  enabled: false
