"""What a run leaves when it ends (`publish`, called by flows/evolve.py): summary.json, report.md,
sr.png and Prefect artifacts."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from seil_core.artifacts import RecordPath, write_json

from .plots import plot
from .summary import prefect_share, stage_rows, success_table


def markdown(summary: dict) -> str:
    lines = ["| round | SR base | SR EMA |", "|---|---|---|"]
    for r in summary["rounds"]:
        lines.append(f"| {r['round']} | {100 * r['success_rate']['base']:.1f} | {100 * r['success_rate']['ema']:.1f} |")
    robust = [
        (r["round"], v, sr) for r in summary["rounds"] for v, sr in (r.get("success_rate_robustness") or {}).items()
    ]
    if robust:
        lines += ["", "| round | LIBERO-PRO variant | SR base | SR EMA |", "|---|---|---|---|"]
        lines += [f"| {k} | {v} | {100 * sr['base']:.1f} | {100 * sr['ema']:.1f} |" for k, v, sr in robust]
    lines += ["", "| round | stage | seconds | cached |", "|---|---|---|---|"]
    for row in stage_rows(summary):
        lines.append(f"| {row['round']} | {row['stage']} | {row['seconds']:.1f} | {'yes' if row['cached'] else ''} |")
    lines += ["", f"wall time {summary['wall_seconds']:.0f} s, Prefect's share {100 * prefect_share(summary):.1f}%"]
    return "\n".join(lines)


def publish(summary: dict[str, Any], run_dir: Path) -> None:
    """Write summary.json, report.md and sr.png under the run folder and post the table to Prefect.
    summary.json holds its paths relative to the run folder (its `run_dir` is "."; the stage records'
    RecordPaths, flows/evolve.py); the dict keeps them as given."""
    summary["prefect_share"] = prefect_share(summary)
    if isinstance(summary.get("run_dir"), (str, Path)) and not isinstance(summary["run_dir"], RecordPath):
        summary["run_dir"] = RecordPath(summary["run_dir"])
    write_json(run_dir / "summary.json", summary)
    (run_dir / "report.md").write_text(markdown(summary) + "\n")
    plot(summary, run_dir / "sr.png")
    from prefect.artifacts import create_markdown_artifact, create_table_artifact

    key = "".join(c if c.isalnum() else "-" for c in summary["name"].lower())
    create_table_artifact(
        success_table(summary),
        key=f"{key}-success-rates",
        description=f"SEIL run {summary['name']}: success rate per round (%)",
    )
    create_markdown_artifact(
        markdown(summary) + f"\n\nPlot: `sr.png` in the run folder (`runs/{summary['name']}` under the artifact root)",
        key=f"{key}-report",
        description=f"SEIL run {summary['name']}: rounds, stage times",
    )
