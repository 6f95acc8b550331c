# Table II (components), row 'evolve-maug': the paper setting with only this changed.
extends: ../paper.yaml
evolution:
  rounds: 4
rollout:
  maug: true
  eaug: false
selector:
  enabled: false
