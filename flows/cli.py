"""The `seil` command line: one app composed from the commands each layer owns.

Heavy imports (torch, simulator, prefect) happen inside the commands, so `seil --help` is fast.
"""
from __future__ import annotations

import typer

from envs import cli as envs_cli
from seil_core import cli as core_cli

app = typer.Typer(
    name="seil",
    help="Self-Evolved Imitation Learning: few-shot policies that improve themselves in simulation.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
core_cli.register(app)
envs_cli.register(app)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
