"""Commands over SEIL's own artifacts (stores, checkpoints); registered on the `seil` app."""
from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add this layer's commands to `app`."""
