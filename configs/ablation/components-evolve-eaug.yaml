# Table II (components), row 'evolve-eaug': the paper setting with only this changed. Its '-' in
# round 1 means no E_aug there: the first harvest runs on the default scenes.
extends: ../paper.yaml
evolution:
  rounds: 4
rollout:
  maug: false
  eaug: true
  eaug_first_round: false
selector:
  enabled: false
