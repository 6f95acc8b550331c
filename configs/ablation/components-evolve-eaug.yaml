# Table II (components), row 'evolve-eaug': the paper setting with only this changed.
extends: ../paper.yaml
rounds: 4
maug: false
eaug: true
use_selector: false
