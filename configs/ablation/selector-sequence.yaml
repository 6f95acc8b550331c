# Table V (selector input): the selector sees the first frame + actions, or actions only.
extends: ../paper.yaml
selector:
  variant: sequence
