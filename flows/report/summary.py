"""One run's summary.json as the report reads it: the views and models measured, the last round,
Table I's methods, a run's success rate in a round (`run_sr`), its stages and how much of its wall
time was spent outside them."""

from __future__ import annotations

MODELS = ("base", "ema")
VIEWS = {"official": "success_rate", "perturbed": "success_rate_perturbed"}  # view -> summary key
VIEW_TITLES = {
    "official": "Official initial states",
    "perturbed": "Official initial states + small E_aug offsets (perturbed)",
}
MODEL_TITLES = {"base": "base model", "ema": "EMA model"}
LAST = "last"  # a run's final round, whichever number it has (runs can stop early on saturation)
# The robustness view's variants are views too, named ROBUSTNESS + variant ("libero-pro:swap"): not in
# VIEWS (the main tables show the official and perturbed views), read by run_sr and `episodes` alike.
ROBUSTNESS = "libero-pro:"
ROBUSTNESS_KEY = "success_rate_robustness"  # a round record's {variant: {model: rate}}
METHODS = {"baseline": 0, "SEIL": LAST}  # Table I: round 0 is the few-shot baseline


def stage_rows(summary: dict) -> list[dict]:
    """Every stage of the run that did work, with its start and duration."""
    rows = [{"round": "-", "stage": name, **s} for name, s in summary["run_stages"].items()]
    for r in summary["rounds"]:
        rows += [{"round": r["round"], "stage": name, **s} for name, s in r["stages"].items()]
    return rows


def busy_seconds(rows: list[dict]) -> float:
    """Length of the union of the stage bodies' time intervals (base and EMA stages overlap)."""
    spans = sorted((r["started"], r["started"] + r["seconds"]) for r in rows if not r["cached"] and r["seconds"] > 0)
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
        row = {
            "round": r["round"],
            "SR base": round(100 * r["success_rate"]["base"], 1),
            "SR EMA": round(100 * r["success_rate"]["ema"], 1),
        }
        for name, sr in sorted(r["per_task"]["base"].items()):
            row[f"base {name[:24]}"] = round(100 * sr, 1)
        rows.append(row)
    return rows


def run_sr(summary: dict, view: str, model: str, round_: int | str) -> float | None:
    """A run's success rate in round `round_` (a number, or LAST); None where the run has no such
    round or did not measure that view."""
    rounds = summary["rounds"]
    if round_ == LAST:
        record = rounds[-1] if rounds else None
    else:
        record = next((r for r in rounds if r["round"] == round_), None)
    if view.startswith(ROBUSTNESS):
        measured = ((record or {}).get(ROBUSTNESS_KEY) or {}).get(view.removeprefix(ROBUSTNESS))
    else:
        measured = record.get(VIEWS[view]) if record else None
    return measured[model] if measured else None


def slug(text: str) -> str:
    """`text` safe for a file name."""
    return "".join(c if c.isalnum() or c in "_." else "-" for c in text)
