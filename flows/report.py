"""A finished run's record: summary JSON, per-round success-rate table (also a Prefect table
artifact), a PNG plot of SR per round (base red, EMA blue, as the paper's Figure 3), time per stage,
and Prefect's share of the wall time."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def stage_rows(summary: dict) -> list[dict]:
    """Every stage of the run that did work, with its start and duration."""
    rows = [{"round": "-", "stage": name, **s} for name, s in summary["run_stages"].items()]
    for r in summary["rounds"]:
        rows += [{"round": r["round"], "stage": name, **s} for name, s in r["stages"].items()]
    return rows


def busy_seconds(rows: list[dict]) -> float:
    """Length of the union of the stage bodies' time intervals (base and EMA stages overlap)."""
    spans = sorted((r["started"], r["started"] + r["seconds"]) for r in rows
                   if not r["cached"] and r["seconds"] > 0)
    total, end = 0.0, float("-inf")
    for a, b in spans:
        if b <= end:
            continue
        total += b - max(a, end)
        end = b
    return total


def prefect_share(summary: dict) -> float:
    """Share of the run's wall time spent outside stage bodies: Prefect (flow/task runs, result
    persistence, the API) plus our cache checks. Meaningful for a run that computed its stages."""
    wall = summary["wall_seconds"]
    return max(0.0, 1.0 - busy_seconds(stage_rows(summary)) / wall) if wall > 0 else 0.0


def success_table(summary: dict) -> list[dict]:
    rows = []
    for r in summary["rounds"]:
        row = {"round": r["round"], "SR base": round(100 * r["success_rate"]["base"], 1),
               "SR EMA": round(100 * r["success_rate"]["ema"], 1)}
        for name, sr in sorted(r["per_task"]["base"].items()):
            row[f"base {name[:24]}"] = round(100 * sr, 1)
        rows.append(row)
    return rows


def plot(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rounds = [r["round"] for r in summary["rounds"]]
    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=120)
    for model, colour, label in (("base", "tab:red", "Base"), ("ema", "tab:blue", "EMA")):
        ax.plot(rounds, [100 * r["success_rate"][model] for r in summary["rounds"]], "o-",
                color=colour, label=label)
    ax.set_xlabel("round")
    ax.set_ylabel("success rate (%)")
    ax.set_xticks(rounds)
    ax.set_ylim(0, 100)
    ax.set_title(f"{summary['config']['suite']}, {summary['config']['shots']}-shot: {summary['name']}")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def markdown(summary: dict) -> str:
    lines = ["| round | SR base | SR EMA |", "|---|---|---|"]
    for r in summary["rounds"]:
        lines.append(f"| {r['round']} | {100 * r['success_rate']['base']:.1f} | {100 * r['success_rate']['ema']:.1f} |")
    lines += ["", "| round | stage | seconds | cached |", "|---|---|---|---|"]
    for row in stage_rows(summary):
        lines.append(f"| {row['round']} | {row['stage']} | {row['seconds']:.1f} | {'yes' if row['cached'] else ''} |")
    lines += ["", f"wall time {summary['wall_seconds']:.0f} s, Prefect's share {100 * prefect_share(summary):.1f}%"]
    return "\n".join(lines)


def publish(summary: dict[str, Any], run_dir: Path) -> None:
    """Write summary.json, report.md and sr.png under the run folder and post the table to Prefect."""
    summary["prefect_share"] = prefect_share(summary)
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    (run_dir / "report.md").write_text(markdown(summary) + "\n")
    plot(summary, run_dir / "sr.png")
    from prefect.artifacts import create_markdown_artifact, create_table_artifact

    key = "".join(c if c.isalnum() else "-" for c in summary["name"].lower())
    create_table_artifact(success_table(summary), key=f"{key}-success-rates",
                          description=f"SEIL run {summary['name']}: success rate per round (%)")
    create_markdown_artifact(markdown(summary) + f"\n\nPlot: `{run_dir / 'sr.png'}`", key=f"{key}-report",
                             description=f"SEIL run {summary['name']}: rounds, stage times")
