"""Commands over SEIL's own artifacts (stores, checkpoints); registered on the `seil` app."""
from __future__ import annotations

import json
from typing import Optional

import typer


def _fail(err: Exception) -> None:
    typer.echo(f"error: {err}", err=True)
    raise typer.Exit(2)


def _inspect(path: str, as_json: bool) -> None:
    from rich.console import Console
    from rich.table import Table

    from seil_core.store import TrajectoryStore

    s = TrajectoryStore.open(path).summary()
    if as_json:
        typer.echo(json.dumps(s, indent=2))
        return
    console = Console()
    console.print(f"[bold]{s['path']}[/bold] (format v{s['format_version']})", soft_wrap=True)
    console.print(f"{s['episodes']} episodes, {s['steps']} steps, {s['successes']} successes, {s['scored']} scored, "
                  f"{s['bytes_on_disk'] / 1e6:.2f} MB on disk", soft_wrap=True)
    console.print(f"fingerprint: {s['fingerprint'] or '(not finished)'}", soft_wrap=True)
    for title, rows in (("task", s["per_task"]), ("source", s["per_source"]), ("round", s["per_round"])):
        table = Table(title=f"per {title}", title_justify="left")
        for col in (title, *(["name"] if title == "task" else []), "episodes", "steps", "successes"):
            table.add_column(col, justify="left" if col in ("name", "source") else "right")
        for key, row in rows.items():
            table.add_row(key, *([row["name"]] if title == "task" else []),
                          *(str(row[c]) for c in ("episodes", "steps", "successes")))
        console.print(table)
    table = Table(title="keys", title_justify="left")
    for col in ("key", "per-step shape", "dtype", "steps per chunk"):
        table.add_column(col)
    for key, k in s["keys"].items():
        table.add_row(key, str(tuple(k["shape"])), k["dtype"], str(k["chunk_steps"]))
    if s["first_frame_shape"]:
        table.add_row("meta/first_frame", str(tuple(s["first_frame_shape"])), "uint8", "")
    console.print(table)


def register(app: typer.Typer) -> None:
    """Add this layer's commands to `app`."""

    # ---- policy training (seil_core/train.py)
    @app.command("train")
    def train_cmd(
        pool: str = typer.Option(..., "--pool", help="Trajectory store to train on (its successful episodes)."),
        out: str = typer.Option(..., "--out", help="Folder for checkpoint-latest.pt and checkpoint-<step>.pt."),
        preset: str = typer.Option("cpu", "--preset", help="Policy config preset: cpu or paper (BAKU)."),
        steps: Optional[int] = typer.Option(None, "--steps", help="Optimizer steps (default: the preset's)."),
        seed: int = typer.Option(0, "--seed", help="Seed for initialisation, batches and dropout."),
        resume: bool = typer.Option(True, "--resume/--no-resume", help="Continue from OUT/checkpoint-latest.pt."),
    ) -> None:
        """Train the BAKU policy and its EMA copy on a pool; prints the final checkpoint."""
        from seil_core.policy import PolicyError
        from seil_core.train import train

        try:
            ckpt = train(pool, out, preset=preset, steps=steps, seed=seed, resume=resume)
        except PolicyError as err:
            typer.echo(f"error: {' '.join(str(err).split())}", err=True)
            raise typer.Exit(2)
        typer.echo(str(ckpt))

    @app.command("inspect")
    def inspect(
        path: str = typer.Argument(..., help="Trajectory store: a local path or an fsspec URL."),
        as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
    ) -> None:
        """Summarise a trajectory store: counts, keys, size.

        Episodes, steps and successes per task, source and round; keys and shapes; bytes on disk;
        the fingerprint once the store is finished.
        """
        from seil_core.store import StoreError

        try:
            _inspect(path, as_json)
        except StoreError as err:
            _fail(err)

    @app.command("import-replay")
    def import_replay(
        src: str = typer.Argument(..., help="Zarr store in diffusion_policy ReplayBuffer layout (path or URL)."),
        out: str = typer.Option(..., "--out", help="Trajectory store to write (replaced if it exists)."),
        task_name: str = typer.Option("", help="Task name recorded on every episode."),
        instruction: str = typer.Option("", help="Language instruction recorded on every episode."),
        task_index: int = typer.Option(0, help="Task index recorded on every episode."),
        source: str = typer.Option("expert", help="expert, base or ema."),
        action_key: str = typer.Option("action", help="The data/ key holding actions."),
        first_frame_key: Optional[str] = typer.Option(None, help="Image key for first frames (default: first uint8 image key)."),
    ) -> None:
        """Import a diffusion_policy ReplayBuffer as a store.

        Reads a Zarr (v2 or v3) group with data/<key> arrays and meta/episode_ends.
        """
        from seil_core.store import StoreError, import_replay_buffer

        try:
            store = import_replay_buffer(src, out, task_index=task_index, task_name=task_name,
                                         instruction=instruction, source=source, action_key=action_key,
                                         first_frame_key=first_frame_key)
        except StoreError as err:
            _fail(err)
        typer.echo(f"{out}: {len(store)} episodes, {store.n_steps} steps, fingerprint {store.fingerprint}")
