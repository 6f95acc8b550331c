"""SEIL's method: trajectory store, policy, EMA, training, rollouts, selector, selection, pool,
evaluation, expert demos (`seil_core.demos`), LIBERO imports (`seil_core.libero_import`), and its
errors (`seil_core.errors`: `SeilError`, re-exported from `envs.errors`, and `PolicyError`).

Plain Python + torch + zarr on the simulator layer `envs/`; no orchestration here (that is
`flows/`, which with the `seil` command line sits on top; nothing here imports it: tests/test_layers.py).
"""

__version__ = "0.1.0"
