"""SR per round plots like the paper's Figure 3: one run's (`plot`, sr.png) and a sweep's, one per
(suite, shots, row) (`write_plots`)."""

from __future__ import annotations

import statistics
from pathlib import Path

from seil_core.config import nest

from .runs import Sweep
from .summary import run_sr, slug
from .tables import groups


def plot_sr(summaries: list[dict], title: str, path: Path) -> None:
    """SR per round as the paper's Figure 3: base red, EMA blue; the mean over the runs with markers
    and their min..max shaded (the spread over seeds); official states solid, perturbed dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rounds = sorted({r["round"] for s in summaries for r in s["rounds"]})
    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=120)
    for model, colour, label in (("base", "tab:red", "Base"), ("ema", "tab:blue", "EMA")):
        for view, style in (("official", "-"), ("perturbed", "--")):
            points = [(k, [100 * v for s in summaries if (v := run_sr(s, view, model, k)) is not None]) for k in rounds]
            points = [(k, vs) for k, vs in points if vs]
            if not points:
                continue
            xs = [k for k, _ in points]
            ax.plot(
                xs,
                [statistics.fmean(vs) for _, vs in points],
                marker="o",
                linestyle=style,
                color=colour,
                label=label + ("" if view == "official" else " (perturbed)"),
            )
            ax.fill_between(
                xs, [min(vs) for _, vs in points], [max(vs) for _, vs in points], color=colour, alpha=0.15, linewidth=0
            )
    ax.set_xlabel("round")
    ax.set_ylabel("success rate (%)")
    ax.set_xticks(rounds)
    ax.set_ylim(0, 100)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot(summary: dict, path: Path) -> None:
    cfg = nest(summary["config"])[0]
    plot_sr([summary], f"{cfg['suite']}, {cfg['demos']['shots']}-shot: {summary['name']}", path)


def plot_name(suite: str, shots: int, row: str) -> str:
    return f"sr-{slug(suite)}-{shots}shot-{slug(row)}.png"


def write_plots(sweep: Sweep, out: Path) -> None:
    for (suite, shots, row), runs in groups(sweep).items():
        summaries = [r.summary for r in runs if r.summary is not None]
        if summaries:
            n = len(summaries)
            plot_sr(
                summaries,
                f"{suite}, {shots}-shot, {row} ({n} seed{'s' if n > 1 else ''})",
                out / plot_name(suite, shots, row),
            )
