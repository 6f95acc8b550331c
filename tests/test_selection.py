"""Selection schemes over one scored store: which successes each picks, in which order."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from seil_core.selection import SCHEMES, SelectionError, categories, choose, disagreement, harvest, select
from seil_core.store import Episode, EpisodeMeta, TrajectoryStore

# task -> [(success, confidence)]; failures carry the extreme confidences, so a scheme that
# looked at them would pick them first
TASKS = {
    0: [(True, 0.5), (True, 0.1), (False, 0.0), (True, 0.9), (True, 0.3), (False, 1.0), (True, 0.7), (True, 0.2)],
    1: [(True, 0.6), (False, 0.01), (True, 0.4)],  # fewer successes than k
    2: [(True, 0.8), (True, 0.8), (True, 0.2), (True, 0.2), (True, 0.5)],  # ties
}


def _scored(path, scored: bool = True) -> TrajectoryStore:
    store = TrajectoryStore.create(path)
    conf = []
    for task, rows in TASKS.items():
        for j, (ok, c) in enumerate(rows):
            meta = EpisodeMeta(
                task_index=task,
                task_name=f"task-{task}",
                instruction="",
                source="base",
                round=1,
                init_state_index=j,
                success=ok,
                extra={"j": j},
            )
            store.append(
                Episode(
                    data={"action": np.full((4 + j, 7), c, np.float32)},
                    meta=meta,
                    first_frame=np.zeros((8, 8, 3), np.uint8),
                )
            )
            conf.append(c)
    if scored:
        store.set_confidence(range(len(store)), conf)
    store.finalize()
    return TrajectoryStore.open(path)


@pytest.fixture
def scored(tmp_path) -> TrajectoryStore:
    return _scored(tmp_path / "scored.zarr")


def _conf(store, indices):
    metas = store.metas()
    return [metas[i].confidence for i in indices]


def test_registry_has_the_papers_four_schemes():
    assert sorted(SCHEMES) == ["ascending", "descending", "mixed", "uniform"]


def test_schemes_choose_different_correctly_ordered_subsets(scored):
    picks = {s: choose(scored, k=3, scheme=s, seed=0)[0] for s in SCHEMES}
    assert _conf(scored, picks["ascending"]) == [0.1, 0.2, 0.3]
    assert _conf(scored, picks["descending"]) == [0.9, 0.7, 0.5]
    assert _conf(scored, picks["mixed"]) == [0.1, 0.2, 0.9]  # odd k: the extra one from the low end
    assert sorted(_conf(scored, choose(scored, k=4, scheme="mixed")[0])) == [0.1, 0.2, 0.7, 0.9]
    assert len(set(picks["uniform"])) == 3
    assert len({frozenset(p) for p in picks.values()}) == 4, picks


def test_successes_only_and_k_above_successes_takes_all(scored):
    successes = set(scored.select(success=True))
    for s in SCHEMES:
        chosen = choose(scored, k=15, scheme=s, seed=1)
        assert set(i for ix in chosen.values() for i in ix) == successes, s
    assert _conf(scored, choose(scored, k=2, scheme="ascending")[1]) == [0.4, 0.6]
    assert _conf(scored, choose(scored, k=5, scheme="descending")[1]) == [0.6, 0.4]


def test_ties_are_broken_by_episode_index(scored):
    first = scored.select(task=2)[0]
    assert choose(scored, k=2, scheme="ascending")[2] == [first + 2, first + 3]
    assert choose(scored, k=2, scheme="descending")[2] == [first, first + 1]


def test_uniform_is_seeded(scored):
    assert choose(scored, k=3, scheme="uniform", seed=5) == choose(scored, k=3, scheme="uniform", seed=5)
    draws = {tuple(choose(scored, k=3, scheme="uniform", seed=s)[0]) for s in range(8)}
    assert len(draws) > 1


def test_select_writes_the_chosen_episodes_deterministically(scored, tmp_path):
    a = select(scored.path, tmp_path / "a.zarr", k=3, scheme="ascending")
    b = select(scored.path, tmp_path / "b.zarr", k=3, scheme="ascending")
    assert a.fingerprint == b.fingerprint
    metas = a.metas()
    assert [m.task_index for m in metas] == [0, 0, 0, 1, 1, 2, 2, 2]
    assert [m.confidence for m in metas[:3]] == [0.1, 0.2, 0.3]
    assert all(m.success and m.round == 1 for m in metas)
    src = scored.metas()
    for m in metas:
        assert m.provenance["fingerprint"] == scored.fingerprint
        original = src[m.provenance["episode"]]
        assert (m.init_state_index, m.extra["j"]) == (original.init_state_index, original.extra["j"])
    assert [m.extra["selection"]["rank"] for m in metas] == [0, 1, 2, 0, 1, 0, 1, 2]
    assert metas[0].extra["selection"]["scheme"] == "ascending"


def test_labels_follow_their_episodes_into_the_selection(scored, tmp_path):
    """`labels` (one per scored episode, e.g. its Fig. 4 category) end up on the episodes selected."""
    labels = [{"category": f"c{i}"} for i in range(len(scored))]
    metas = select(scored.path, tmp_path / "a.zarr", k=3, scheme="descending", labels=labels).metas()
    assert [m.extra["category"] for m in metas] == [f"c{m.provenance['episode']}" for m in metas]
    assert "selection" in metas[0].extra and "j" in metas[0].extra
    with pytest.raises(SelectionError, match=f"2 labels for its {len(scored)} episodes"):
        select(scored.path, tmp_path / "b.zarr", labels=labels[:2])


def test_errors(scored, tmp_path):
    with pytest.raises(SelectionError, match="unknown selection scheme 'best'.*ascending, descending, mixed, uniform"):
        select(scored.path, tmp_path / "x.zarr", scheme="best")
    with pytest.raises(SelectionError, match="k .* must be >= 1, got 0"):
        select(scored.path, tmp_path / "x.zarr", k=0)
    unscored = _scored(tmp_path / "unscored.zarr", scored=False)
    with pytest.raises(SelectionError, match="no confidence.*seil selector score"):
        choose(unscored, scheme="ascending")
    assert sum(map(len, choose(unscored, k=2, scheme="uniform").values())) == 6
    assert not (tmp_path / "x.zarr").exists()


def test_cli(scored, tmp_path):
    from flows.cli import app

    runner = CliRunner()
    r = runner.invoke(
        app, ["select", "--scored", scored.path, "--k", "2", "--scheme", "mixed", "--out", str(tmp_path / "s.zarr")]
    )
    assert r.exit_code == 0, r.output
    assert "task 0 task-0: 2 of 6 successes" in r.output
    assert len(TrajectoryStore.open(tmp_path / "s.zarr")) == 6
    r = runner.invoke(app, ["select", "--scored", scored.path, "--scheme", "best", "--out", str(tmp_path / "t.zarr")])
    assert r.exit_code == 2
    assert r.output.strip().count("\n") == 0 and "valid: ascending" in r.output


def _recorded(source: str, scenes: str, wins: list[bool], task: int = 0) -> list[EpisodeMeta]:
    """Rollout metas of one set: episode j of `task` succeeded where wins[j]."""
    return [
        EpisodeMeta(
            task_index=task,
            task_name=f"task-{task}",
            instruction="",
            source=source,
            success=w,
            eaug_offsets={"obj": [0.01, 0.0]} if scenes == "eaug" else {},
            extra={"episode": j, "scenes": scenes},
        )
        for j, w in enumerate(wins)
    ]


def test_fig4_categories_where_the_mix_defines_them():
    """P1 base only, P2/P3 both (base/EMA episode), P4 EMA only on the same default scene, P5 an EMA
    success under E_aug; None for failures and wherever the other model did not roll out the scene."""
    base = _recorded("base", "default", [True, True, False, False])
    ema = _recorded("ema", "default", [False, True, True, False])
    ema_eaug = _recorded("ema", "eaug", [True, False, True, True])
    assert categories(base + ema + ema_eaug) == [
        *("P1", "P2", None, None),
        *(None, "P3", "P4", None),
        *("P5", None, "P5", "P5"),
    ]
    # the paper's P1+P2+P5 mix: no EMA episode on default scenes, so base successes are not split
    assert categories(base + ema_eaug) == [None, None, None, None, "P5", None, "P5", "P5"]
    # today's mix under E_aug: no default scene, no P1-P4; a base success under E_aug has no category
    base_eaug = _recorded("base", "eaug", [True, False, False, False])
    assert categories(base_eaug + ema_eaug) == [None] * 4 + ["P5", None, "P5", "P5"]
    # a lost partner (not in the store) leaves the success uncategorised; another task is another scene
    assert categories(base + ema[:1]) == ["P1", None, None, None, None]
    assert categories(_recorded("base", "default", [True], task=1) + ema) == [None] * 5


def test_maug_disagreement_counts_start_states_where_exactly_one_model_succeeds():
    base = _recorded("base", "default", [True, True, False, False])
    ema = _recorded("ema", "default", [False, True, True, False])
    ema_eaug = _recorded("ema", "eaug", [True, True, True, True])
    # default scenes on both sides where both rolled them out (start 0 and 2 disagree)
    assert disagreement(base + ema + ema_eaug) == {
        "scenes": "default/default",
        "pairs": 4,
        "exactly_one": 2,
        "fraction": 0.5,
    }
    # else the scenes each rolled out (P1+P2+P5: base on default, EMA under E_aug of the same starts)
    assert disagreement(base + ema_eaug) == {"scenes": "default/eaug", "pairs": 4, "exactly_one": 2, "fraction": 0.5}
    assert disagreement(base + ema[:3]) == {
        "scenes": "default/default",
        "pairs": 3,
        "exactly_one": 2,
        "fraction": 0.6667,
    }
    assert disagreement(base) is None


def test_harvest_counts_sets_categories_and_the_selected():
    recorded = _recorded("base", "default", [True, True, False]) + _recorded("ema", "default", [False, True, True])
    selected = [
        m.model_copy(update={"extra": {**m.extra, "category": c}}) for m, c in zip(recorded, categories(recorded)) if c
    ]
    h = harvest(recorded, selected[:2])
    assert h["sets"] == {
        "base-default": {"episodes": 3, "successes": 2},
        "ema-default": {"episodes": 3, "successes": 2},
    }
    assert h["categories"] == {"P1": 1, "P2": 1, "P3": 1, "P4": 1}
    assert h["selected_categories"] == {"P1": 1, "P2": 1}
    assert h["disagreement"]["exactly_one"] == 2
