# Table II (components), row 'seil': the paper setting with only this changed.
extends: ../paper.yaml
evolution:
  rounds: 4
rollout:
  maug: true
  eaug: true
selector:
  enabled: true
