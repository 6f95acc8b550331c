"""The simulator layer on robosuite/MuJoCo: LIBERO tasks and suites (`envs.suites`), one task as an
env (`envs.libero_env`), E_aug perturbation (`envs.eaug`), the scripted experts (`envs.experts`),
simulator worker processes (`envs.workers`) and `SeilError`, the project's error base (`envs.errors`).

It imports nothing from `seil_core/` or `flows/` (tests/test_layers.py). Importing this package
loads nothing: import the modules themselves (`from envs.libero_env import make`). It keeps no
lazy re-exports on purpose: a stage's cache key covers every module its code names, parent
packages included (flows/caching.py), so a table here naming `envs.libero_env` would tie every
stage that imports `envs.errors` (training, selection, pooling) to the simulator's code.
"""
