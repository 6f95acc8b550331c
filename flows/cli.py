"""The `seil` command line: one app composed from the commands each layer owns.

Heavy imports (torch, simulator, prefect) happen inside the commands, so `seil --help` is fast.
"""
from __future__ import annotations

import os
import signal
import sys
from pathlib import Path
from typing import Optional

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


def prefect_env(root: str | Path = "artifacts") -> None:
    """Prefect settings every SEIL process uses, set before prefect is imported: a PREFECT_HOME
    under the artifact root (prefect creates it on import), no telemetry, a start-up timeout that
    survives a loaded 2-core machine."""
    os.environ.setdefault("PREFECT_HOME", str(Path(root).resolve() / ".prefect"))
    Path(os.environ["PREFECT_HOME"]).mkdir(parents=True, exist_ok=True)  # its SQLite DB lives there
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "600")
    os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")


def exit_on_sigterm() -> None:
    """Turn SIGTERM (`kill`, a scheduler's stop) into a normal exit, as Ctrl-C already is: the flow
    unwinds, Prefect marks the run crashed and stops its temporary server, instead of the process
    vanishing and leaving that server (a uvicorn child) running. Finished stages stay done either way.
    (Inside a flow Prefect's own SIGTERM handler takes over and raises its TerminationSignal; the
    flows then interrupt the stages running in their threads: flows.stages.interrupt_stages_on_exit.)"""
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))


@app.command("evolve")
def evolve_cmd(
    config: Path = typer.Option(..., help="Run config YAML (see configs/)."),
    name: Optional[str] = typer.Option(None, help="Run name: artifacts go to ROOT/runs/NAME (default: the config's file name)."),
    root: str = typer.Option("artifacts", help="Artifact root folder (local or a shared mount)."),
    dask_address: Optional[str] = typer.Option(None, help="Run the rounds' stages on a Dask cluster (tcp://HOST:PORT; see deploy/README.md)."),
    dask_local: int = typer.Option(0, help="Run the rounds' stages on a local Dask cluster of N worker processes."),
) -> None:
    """Run a SEIL evolution locally; re-running the same command resumes it.

    Uses Prefect's temporary local API (no server needed). Finished stages come back cached; a
    stage whose artifact was deleted or overwritten re-runs, and so does everything after it."""
    from seil_core.config import ConfigError, RunConfig

    try:
        cfg = RunConfig.from_yaml(config)
    except ConfigError as e:
        typer.secho(f"error: {e}", fg=typer.colors.RED, err=True)
        raise typer.Exit(2)
    if "://" in root and not root.startswith("file://"):
        typer.secho(f"error: --root {root}: evolve needs a folder (local or a shared mount); object-store "
                    "roots work for stores (seil_core.artifacts) but not yet for runs", fg=typer.colors.RED, err=True)
        raise typer.Exit(2)
    prefect_env(root)
    exit_on_sigterm()
    from flows.evolve import evolve

    summary = evolve(cfg, name=name or config.stem, root=root, dask_address=dask_address, dask_local=dask_local)
    typer.echo("")
    for r in summary["rounds"]:
        cached = [s for s, v in r["stages"].items() if v["cached"]]
        typer.echo(f"round {r['round']}: SR base {100 * r['success_rate']['base']:.1f}%  "
                   f"EMA {100 * r['success_rate']['ema']:.1f}%"
                   + (f"  (cached: {', '.join(cached)})" if cached else ""))
    typer.echo(f"run folder: {summary['run_dir']}  wall {summary['wall_seconds']:.0f} s  "
               f"Prefect share {100 * summary['prefect_share']:.1f}%")


@app.command("sweep")
def sweep_cmd(
    config: Path = typer.Option(..., help="Sweep config YAML (see configs/sweeps/)."),
    root: str = typer.Option("artifacts", help="Artifact root folder."),
    seeds: Optional[list[int]] = typer.Option(None, "--seed", help="Run only this seed (repeatable); default: all of the sweep's."),
    suites: Optional[list[str]] = typer.Option(None, "--suite", help="Run only this suite (repeatable); default: all of the sweep's."),
    dry_run: bool = typer.Option(False, help="List the runs and whether each is finished, run nothing."),
) -> None:
    """Run a sweep: the product of suites x shots x ablation rows x seeds, each an evolve run with its
    own folder (seed-major order). Re-running skips finished runs and resumes the rest; stages that
    runs share (the same config, inputs and code) are computed once and copied."""
    from seil_core.config import ConfigError

    from flows.sweep import finished, load_sweep, not_selected

    try:
        _, runs = load_sweep(config)
    except ConfigError as e:
        typer.secho(f"error: {e}", fg=typer.colors.RED, err=True)
        raise typer.Exit(2)
    for what, asked, valid in (("--seed", seeds, sorted({r.seed for r in runs})),
                               ("--suite", suites, list(dict.fromkeys(r.suite for r in runs)))):
        bad = [a for a in asked or [] if a not in valid]
        if bad:
            typer.secho(f"error: {what} {', '.join(map(str, bad))}: not in {config} (its values: "
                        f"{', '.join(map(str, valid))})", fg=typer.colors.RED, err=True)
            raise typer.Exit(2)
    if dry_run:
        from seil_core.artifacts import ArtifactRoot

        artifacts = ArtifactRoot(root)
        for r in runs:
            done = finished(Path(artifacts.run_dir(r.run)), r.config)
            skipped = not_selected(r, seeds, suites)
            state = ("finished" if done else f"not run ({' and '.join(skipped)} not selected)" if skipped
                     else "to run" if done is False else "to rerun")
            typer.echo(f"{state:<8}  {r.run}"
                       + ("  (finished by other stage code; only changed stages recompute)" if done is None and not skipped else ""))
        return
    prefect_env(root)
    exit_on_sigterm()
    from flows.sweep import sweep

    record = sweep(str(config), root=root, seeds=seeds, suites=suites)
    typer.echo("")
    for entry in record["runs"]:
        typer.echo(f"{entry['status']:<10.10}  {entry['run']}")
    typer.echo(f"sweep record: {Path(root) / 'sweeps' / record['name'] / 'sweep.json'}  "
               f"(tables: seil report {Path(root) / 'sweeps' / record['name']})")


@app.command("serve")
def serve_cmd(
    port: int = typer.Option(4200, help="Port of the Prefect server (UI at http://127.0.0.1:PORT)."),
    config: Path = typer.Option(Path("configs/demo.yaml"), help="Default parameters of the evolve deployment."),
    cron: Optional[str] = typer.Option(None, help="Schedule the evolve deployment, e.g. '0 2 * * *' (nightly)."),
    root: str = typer.Option("artifacts", help="Artifact root (PREFECT_HOME lives under it)."),
) -> None:
    """Start a Prefect server on 127.0.0.1 and serve the evolve, eval and demos deployments."""
    from seil_core.config import ConfigError, RunConfig

    try:
        default = RunConfig.from_yaml(config)
    except ConfigError as e:
        typer.secho(f"error: {e}", fg=typer.colors.RED, err=True)
        raise typer.Exit(2)
    prefect_env(root)
    os.environ["PREFECT_API_URL"] = f"http://127.0.0.1:{port}/api"
    from flows.serve import deployments, start_server

    log = Path(os.environ["PREFECT_HOME"]) / "server.log"
    proc = start_server(port, log)
    typer.echo(f"Prefect UI: http://127.0.0.1:{port}  (server log: {log})")
    try:
        from prefect import serve

        serve(*deployments(default, cron=cron, root=root))
    finally:
        proc.terminate()
        proc.wait(30)


@app.command("report")
def report_cmd(
    folder: Path = typer.Argument(..., help="A run folder (ROOT/runs/NAME, with summary.json) or a sweep folder (ROOT/sweeps/NAME, with sweep.json)."),
    out: Optional[Path] = typer.Option(None, help="Folder for report.md, the CSVs and the plots (default: FOLDER itself; a run's own report.md is replaced by this fuller one)."),
) -> None:
    """Tables of finished runs: Table I (baseline vs SEIL per suite and shot), the ablation rows round
    by round, per-round success rates, time per stage; the same as CSV, and SR-per-round plots.

    Reads only the JSON files, so it works on runs copied from elsewhere; a sweep's unfinished or
    failed runs are listed as missing. Prints the markdown."""
    from flows.report import ReportError, report

    try:
        md = report(folder, out)
    except ReportError as e:
        typer.secho(f"error: {e}", fg=typer.colors.RED, err=True)
        raise typer.Exit(2)
    typer.echo(md)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
