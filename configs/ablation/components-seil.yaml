# Table II (components), row 'seil': the paper setting with only this changed.
extends: ../paper.yaml
rounds: 4
maug: true
eaug: true
use_selector: true
