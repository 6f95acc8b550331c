"""The run's initial-state manifest (`<run>/init_states.json`): where every demo, rollout and
evaluation episode of the run started, and whether the three sources are disjoint.

Evaluation starts from LIBERO's official initial states; demos and rollouts (by default) from fresh
placements (envs/placements.py). Every episode records its start: `init_source` ('official' /
'sampled'), the official index or the placement's seed, and `start_digest`, the sha1 of the start
state before E_aug (envs/placements.state_digest). The manifest lists them per artifact and checks
that no demo or rollout start is an evaluation start (by digest). A demo store brought by the user
may not say where its episodes started: those are listed as 'unknown' and the check says so.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from seil_core.artifacts import write_json

MANIFEST = "init_states.json"


def _store_starts(path: Path) -> list[dict[str, Any]]:
    from seil_core.store import TrajectoryStore

    out = []
    for i, m in enumerate(TrajectoryStore.open(path).metas()):
        x = m.extra or {}
        out.append(
            {
                "episode": i,
                "task_index": m.task_index,
                "source": m.source,
                "round": m.round,
                "init_source": x.get("init_source") or ("official" if m.init_state_index >= 0 else "unknown"),
                "init_state_index": m.init_state_index if m.init_state_index >= 0 else None,
                "placement_seed": x.get("placement_seed"),
                "start_digest": x.get("start_digest"),
                "eaug_offsets": m.eaug_offsets,
                "success": m.success,
            }
        )
    return out


def _eval_starts(path: Path) -> dict[str, list[dict[str, Any]]]:
    record = json.loads(path.read_text())
    keep = ("task_index", "episode", "init_source", "init_state_index", "start_digest", "seed", "eaug_offsets")
    return {
        view: [{k: e.get(k) for k in keep} | {"init_source": e.get("init_source") or "official"} for e in r["episodes"]]
        for view, r in record.items()
        if isinstance(r, dict) and "episodes" in r
    }


def collect(run_dir: str | Path) -> dict[str, Any]:
    """The manifest of a run folder: its demos (demos.zarr), each round's rollouts
    (round-*/rollouts-*.zarr) and evaluations (round-*/eval-*.json, every view), and the check."""
    run_dir = Path(run_dir)
    demos = {"demos.zarr": _store_starts(run_dir / "demos.zarr")} if (run_dir / "demos.zarr").exists() else {}
    rollouts, evaluation = {}, {}
    for rd in sorted(run_dir.glob("round-*")):
        for store in sorted(rd.glob("rollouts-*.zarr")):
            rollouts[f"{rd.name}/{store.name}"] = _store_starts(store)
        for ev in sorted(rd.glob("eval-*.json")):
            for view, rows in _eval_starts(ev).items():
                evaluation[f"{rd.name}/{ev.name}:{view}"] = rows
    return {"demos": demos, "rollouts": rollouts, "evaluation": evaluation, "check": check(demos, rollouts, evaluation)}


def check(demos: dict, rollouts: dict, evaluation: dict) -> dict[str, Any]:
    """Disjointness of the training starts (demos, rollouts) from the evaluation starts, by
    start digest: `disjoint` True / False, or None when some training start is unknown (a
    user's store that does not say) and no overlap was found among the known ones."""
    eval_digests = {e["start_digest"] for rows in evaluation.values() for e in rows if e.get("start_digest")}
    overlaps, unknown, counted = [], 0, {}
    for groups in (demos, rollouts):
        for name, rows in groups.items():
            for e in rows:
                counted[e["init_source"]] = counted.get(e["init_source"], 0) + 1
                d = e.get("start_digest")
                if d is None:
                    unknown += 1
                elif d in eval_digests:
                    overlaps.append({"artifact": name, "episode": e["episode"], "task_index": e["task_index"]})
    disjoint = False if overlaps else (None if unknown else True)
    return {
        "disjoint": disjoint,
        "overlaps": overlaps,
        "unknown_training_starts": unknown,
        "training_starts_by_source": counted,
        "evaluation_starts": len(eval_digests),
    }


def write(run_dir: str | Path) -> dict[str, Any]:
    """Collect the run folder's manifest and write it to `<run>/init_states.json`; returns its check."""
    manifest = collect(run_dir)
    write_json(Path(run_dir) / MANIFEST, manifest)
    return manifest["check"]


def describe(result: dict[str, Any]) -> str:
    """One line for the run's log."""
    n = sum(result["training_starts_by_source"].values())
    if result["disjoint"] is False:
        first = result["overlaps"][0]
        return (
            f"initial states: {len(result['overlaps'])} of {n} demo/rollout starts are evaluation starts "
            f"(first: {first['artifact']} episode {first['episode']}); the evaluation includes replayed scenes"
        )
    if result["disjoint"] is None:
        return (
            f"initial states: {result['unknown_training_starts']} of {n} demo/rollout starts are unknown "
            "(a store that does not record them); the known ones are disjoint from evaluation"
        )
    return f"initial states: {n} demo/rollout starts, none an evaluation start ({result['evaluation_starts']} of those)"
