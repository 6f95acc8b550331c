# Table II (components), row 'baseline': the paper setting with only this changed.
extends: ../paper.yaml
evolution:
  rounds: 0
