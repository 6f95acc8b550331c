"""Selection: which recorded successes of a round enter the pool (the paper, "Trajectory selector").

Per task, from the recorded SUCCESSES only, a scheme picks k (default 15, the paper's); with fewer
successes than k it takes them all. Schemes live in a registry keyed by name (as MimicGen's
selection strategies do), so a new one is one decorated function:

    uniform     k at random (seeded); needs no confidence
    descending  highest confidence first
    ascending   lowest confidence first: the trajectories least like the expert demos of their
                task, i.e. the most novel ones (the paper's choice and our default)
    mixed       half from each end; with odd k the extra one comes from the low end (ascending)

Ties in confidence are broken by episode index, so every scheme is deterministic given its seed.

The round's harvest, as its summary records it: each recorded episode's category in the paper's
Fig. 4 (`categories`: P1-P5, where the rollout mix defines them), the start states where exactly
one of base/EMA succeeded (`disagreement`) and the counts per rollout set (`harvest`). Here, not in
seil_core.rollout, so that the select stage, which computes them, imports nothing of the simulator.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from seil_core.errors import SeilError
from seil_core.store import TrajectoryStore, open_finished, write_subset

DEFAULT_K = 15  # selected per task per round (paper)
DEFAULT_SCHEME = "ascending"  # the paper's choice


class SelectionError(SeilError):
    """Bad selection input (unknown scheme, k < 1, unscored episodes); the message says what to do."""


# A scheme maps the confidences of one task's successes (NaN where unscored), k < len, and a seeded
# generator to the positions it picks, in the order it ranks them.
Scheme = Callable[[np.ndarray, int, np.random.Generator], np.ndarray]
SCHEMES: dict[str, Scheme] = {}
NEEDS_CONFIDENCE: set[str] = set()


def register_scheme(name: str, *, needs_confidence: bool = True) -> Callable[[Scheme], Scheme]:
    def add(fn: Scheme) -> Scheme:
        if name in SCHEMES:
            raise ValueError(f"selection scheme {name!r} is already registered")
        SCHEMES[name] = fn
        if needs_confidence:
            NEEDS_CONFIDENCE.add(name)
        return fn

    return add


def _by_confidence(confidence: np.ndarray) -> np.ndarray:
    return np.argsort(confidence, kind="stable")  # lowest first, ties by position


@register_scheme("uniform", needs_confidence=False)
def uniform(confidence: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    return rng.choice(len(confidence), size=k, replace=False)


@register_scheme("descending")
def descending(confidence: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    return np.argsort(-confidence, kind="stable")[:k]


@register_scheme("ascending")
def ascending(confidence: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    return _by_confidence(confidence)[:k]


@register_scheme("mixed")
def mixed(confidence: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    order = _by_confidence(confidence)
    n_low = k - k // 2  # odd k: one more from the low end
    return np.concatenate([order[:n_low], order[::-1][: k // 2]])


def check(scheme: str, k: int) -> None:
    """Raise SelectionError for an unknown scheme or k < 1."""
    if scheme not in SCHEMES:
        raise SelectionError(f"unknown selection scheme {scheme!r}; valid: {', '.join(sorted(SCHEMES))}")
    if k < 1:
        raise SelectionError(f"k (episodes selected per task) must be >= 1, got {k}")


def choose(
    store: TrajectoryStore, k: int = DEFAULT_K, scheme: str = DEFAULT_SCHEME, seed: int = 0
) -> dict[int, list[int]]:
    """Per task index: the store indices `scheme` selects among its successes, in the scheme's order."""
    check(scheme, k)
    metas = store.metas()
    chosen = {}
    for task in sorted({m.task_index for m in metas}):
        successes = [i for i in store.select(task=task, success=True)]
        conf = np.array([np.nan if metas[i].confidence is None else metas[i].confidence for i in successes])
        if scheme in NEEDS_CONFIDENCE and np.isnan(conf).any():
            first = successes[int(np.argmax(np.isnan(conf)))]
            raise SelectionError(
                f"{store.path}: episode {first} (task {metas[first].task_name}) has no confidence; "
                f"scheme {scheme!r} needs scored rollouts (run `seil selector score` first)"
            )
        if len(successes) <= k:
            picks = np.arange(len(successes)) if scheme == "uniform" else SCHEMES[scheme](conf, len(successes), None)
        else:
            # one generator per task (seed, task): a task's pick does not depend on the other tasks
            picks = SCHEMES[scheme](conf, k, np.random.default_rng([seed, task]))
        chosen[task] = [successes[int(p)] for p in picks]
    return chosen


def select(
    scored_path: str | Path,
    out_path: str | Path,
    k: int = DEFAULT_K,
    scheme: str = DEFAULT_SCHEME,
    seed: int = 0,
    labels: Sequence[dict] | None = None,
) -> TrajectoryStore:
    """The selected episodes of the scored store, task by task in the scheme's order, as a new store.
    Each keeps its metadata; `extra["selection"]` records {scheme, k, seed, rank}. `labels`: one dict
    per episode of the scored store, added to the `extra` of those selected (e.g. their Fig. 4
    category)."""
    check(scheme, k)
    src = open_finished(scored_path)
    if labels is not None and len(labels) != len(src):
        raise SelectionError(f"{scored_path}: {len(labels)} labels for its {len(src)} episodes; give one per episode")
    chosen = choose(src, k, scheme, seed)
    metas = src.metas()
    indices = [i for task in sorted(chosen) for i in chosen[task]]
    ranks = [r for task in sorted(chosen) for r in range(len(chosen[task]))]
    extra = [
        {
            **metas[i].extra,
            **(labels[i] if labels is not None else {}),
            "selection": {"scheme": scheme, "k": k, "seed": seed, "rank": r},
        }
        for i, r in zip(indices, ranks)
    ]
    return write_subset(src, indices, out_path, extra=extra)


# ----------------------------------------------------------------------------- the round's harvest
CATEGORIES = ("P1", "P2", "P3", "P4", "P5")


def scenes_of(meta) -> str:
    """'default' or 'eaug': the scenes a rollout episode started from (stores before the field was
    recorded: by its E_aug offsets)."""
    return meta.extra.get("scenes") or ("eaug" if meta.eaug_offsets else "default")


def _by_start(metas) -> dict[tuple[str, str, int, int], bool]:
    # (source, scenes, task, j) -> success, for every recorded episode (lost ones are not recorded)
    return {(m.source, scenes_of(m), m.task_index, int(m.extra["episode"])): m.success for m in metas}


def categories(metas) -> list[str | None]:
    """The paper's Fig. 4 category of each recorded episode (EpisodeMeta list), where the round's
    rollouts define it: P1 a base success on a default scene whose EMA episode (the same task and
    start j) failed, P2 both succeeded (the base episode), P3 both succeeded (the EMA one), P4 an
    EMA-only success on a default scene, P5 an EMA success under E_aug. None: a failure, a base
    success under E_aug (no category of the paper's), or a default-scene success whose other model
    did not roll out that scene (the mix 'base-default-ema-eaug') or lost it."""
    outcome = _by_start(metas)
    out: list[str | None] = []
    for m in metas:
        scenes, j = scenes_of(m), int(m.extra["episode"])
        other = outcome.get(("ema" if m.source == "base" else "base", "default", m.task_index, j))
        if not m.success or m.source not in ("base", "ema"):
            out.append(None)
        elif m.source == "ema" and scenes == "eaug":
            out.append("P5")
        elif scenes != "default" or other is None:
            out.append(None)
        elif m.source == "base":
            out.append("P2" if other else "P1")
        else:
            out.append("P3" if other else "P4")
    return out


def disagreement(metas) -> dict | None:
    """M_aug's disagreement: over the rollout start states (task, j) that both the base and the EMA
    model rolled out, the fraction where exactly one of them succeeded; on default scenes where
    both rolled them out, else on the scenes each did (E_aug's offsets then differ between the
    two). None: only one model rolled out."""
    outcome = _by_start(metas)
    sets = {(src, sc) for src, sc, _, _ in outcome}
    base = sorted(sc for src, sc in sets if src == "base")
    ema = sorted(sc for src, sc in sets if src == "ema")
    if not base or not ema:
        return None
    same = [sc for sc in base if sc in ema]
    b, e = (same[0], same[0]) if same else (base[0], ema[0])
    pairs = [
        (won, outcome[("ema", e, task, j)])
        for (src, sc, task, j), won in outcome.items()
        if src == "base" and sc == b and ("ema", e, task, j) in outcome
    ]
    one = sum(x != y for x, y in pairs)
    return {
        "scenes": f"{b}/{e}",
        "pairs": len(pairs),
        "exactly_one": one,
        "fraction": float(f"{one / len(pairs):.4f}") if pairs else None,
    }


def harvest(recorded, selected) -> dict:
    """One round's harvest for its summary: episodes and successes per rollout set (model and
    scenes), successes per Fig. 4 category (`categories`), the selected episodes per category (as
    they recorded it), and M_aug's disagreement. `recorded`, `selected`: EpisodeMeta lists."""
    sets: dict[str, dict[str, int]] = {}
    for m in recorded:
        cell = sets.setdefault(f"{m.source}-{scenes_of(m)}", {"episodes": 0, "successes": 0})
        cell["episodes"] += 1
        cell["successes"] += m.success

    def count(labels) -> dict[str, int]:
        labels = list(labels)
        return {c: n for c in CATEGORIES if (n := labels.count(c))}

    return {
        "sets": dict(sorted(sets.items())),
        "categories": count(categories(recorded)),
        "selected_categories": count(m.extra.get("category") for m in selected),
        "disagreement": disagreement(recorded),
    }
