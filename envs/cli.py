"""Commands that need the simulator (demo generation, LIBERO import); registered on the `seil` app."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from seil_core.cli import _fail


def parse_tasks(value: Optional[str]) -> Optional[list]:
    """`--tasks` as given: comma-separated task indices or names; None or empty: all tasks."""
    if not value:
        return None
    return [int(t) if t.strip().isdigit() else t.strip() for t in value.split(",") if t.strip()]


def register(app: typer.Typer) -> None:
    """Add this layer's commands to `app`."""

    @app.command("demos")
    def demos(
        suite: str = typer.Option(..., help="LIBERO suite: libero_spatial, libero_object, libero_goal, libero_10."),
        shots: int = typer.Option(..., min=1, help="Successful expert demos per task (N in the paper: 1, 2, 4, 8)."),
        out: Path = typer.Option(..., help="Output trajectory store (a folder)."),
        tasks: Optional[str] = typer.Option(None, help="Comma-separated task indices or names (default: all ten)."),
        obs: str = typer.Option("state", help="Observation mode: 'state' (proprio + object poses) or 'rgb' (cameras + proprio)."),
        image_size: int = typer.Option(128, help="Camera resolution in rgb mode (pixels)."),
        eaug: float = typer.Option(0.0, help="E_aug magnitude in metres for the demos' initial states (0: official states only)."),
        seed: int = typer.Option(0, help="Seed for E_aug offsets."),
        workers: int = typer.Option(2, min=1, help="Simulator worker processes."),
        overwrite: bool = typer.Option(False, help="Replace OUT if it exists."),
    ) -> None:
        """Scripted-expert demos: N successes per task from distinct official initial states."""
        from rich.console import Console

        from envs.demos import DemoError, generate_demos
        from envs.eaug import EAug

        console = Console(stderr=True)
        try:
            store = generate_demos(
                suite, shots, out, tasks=parse_tasks(tasks), obs=obs, image_size=image_size,
                eaug=EAug(magnitude=eaug) if eaug > 0 else None, seed=seed, workers=workers,
                overwrite=overwrite, progress=lambda msg: console.print(f"[dim]{msg}[/dim]"),
            )
        except (ValueError, FileExistsError, DemoError) as e:
            _fail(str(e))
        console.print(f"wrote {len(store)} expert demos ({store.n_steps} steps) to {out}")

    @app.command("import-libero")
    def import_libero_cmd(
        files: list[Path] = typer.Argument(..., help="Official LIBERO HDF5 demo files (one per task)."),
        shots: int = typer.Option(..., min=1, help="Demos per task, spread evenly over each file."),
        out: Path = typer.Option(..., help="Output trajectory store."),
        obs: str = typer.Option("rgb", help="'rgb': copy the recorded cameras + proprio; 'state': replay the recorded sim states to compute state observations."),
        overwrite: bool = typer.Option(False, help="Replace OUT if it exists."),
    ) -> None:
        """Convert official LIBERO HDF5 demos into a trajectory store (source: expert)."""
        from envs.libero_import import LiberoImportError, import_libero

        try:
            store = import_libero(files, out, shots=shots, obs=obs, overwrite=overwrite,
                                  progress=lambda msg: typer.echo(msg, err=True))
        except (ValueError, LiberoImportError) as e:
            _fail(str(e))
        typer.echo(f"imported {len(store)} demos ({store.n_steps} steps) into {out}")
