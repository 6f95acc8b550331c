# Table II (components), row 'evolve': the paper setting with only this changed.
extends: ../paper.yaml
evolution:
  rounds: 4
rollout:
  maug: false
  eaug: false
selector:
  enabled: false
