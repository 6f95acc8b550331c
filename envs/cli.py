"""Commands that need the simulator (demo generation, LIBERO import); registered on the `seil` app."""
from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add this layer's commands to `app`."""
