# Table II (components), row 'evolve': the paper setting with only this changed.
extends: ../paper.yaml
rounds: 4
maug: false
eaug: false
use_selector: false
