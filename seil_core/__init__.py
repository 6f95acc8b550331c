"""SEIL's method: trajectory store, policy, EMA, training, rollouts, selector, selection, pool.

Plain Python + torch + zarr; no orchestration here (that is `flows/`).
"""
__version__ = "0.1.0"
