# Table II (components), row 'evolve-maug-eaug': the paper setting with only this changed.
extends: ../paper.yaml
rounds: 4
maug: true
eaug: true
use_selector: false
