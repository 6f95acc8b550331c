"""Prefect flows wiring `seil_core` stages into resumable round DAGs, plus the `seil` CLI."""
