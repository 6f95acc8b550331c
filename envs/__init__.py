"""Simulator suites on robosuite/MuJoCo: LIBERO tasks, scripted experts, E_aug perturbation.

`make`, `list_tasks`, `get_task`, `EAug` are re-exported lazily: importing this package (the CLI
does) does not load MuJoCo or robosuite.
"""

_EXPORTS = {"make": "envs.libero_env", "LiberoEnv": "envs.libero_env",
            "list_tasks": "envs.suites", "get_task": "envs.suites", "init_states": "envs.suites",
            "SUITES": "envs.suites", "EAug": "envs.eaug"}


def __getattr__(name):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'envs' has no attribute {name!r}")
