# Table II (components), row 'evolve-maug': the paper setting with only this changed.
extends: ../paper.yaml
rounds: 4
maug: true
eaug: false
use_selector: false
