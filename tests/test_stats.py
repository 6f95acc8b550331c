"""seil_core/stats.py: Wilson intervals, pairing by episode, the hierarchical bootstrap of a paired
difference, McNemar's exact test, the three-way verdict and the minimum detectable difference, on
synthetic outcomes with known answers."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from seil_core.stats import (
    episode_key,
    mcnemar_exact,
    mcnemar_exact_counts,
    minimum_detectable_difference,
    pair_outcomes,
    paired_difference,
    paired_difference_nested,
    pairs_by_seed,
    rate_summary,
    rate_summary_from_counts,
    t_quantile,
    verdict,
    wilson,
)


def pairs(n: int, a_only: int, b_only: int, both: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """n paired outcomes: `both` where both arms succeed, `a_only` / `b_only` discordant, the rest
    where both fail."""
    a = np.zeros(n, bool)
    b = np.zeros(n, bool)
    a[:both] = b[:both] = True
    a[both : both + a_only] = True
    b[both + a_only : both + a_only + b_only] = True
    return a, b


def test_wilson_known_values():
    assert wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert wilson(20, 40) == pytest.approx((0.3520, 0.6480), abs=1e-4)
    lo, hi = wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(1.96**2 / (10 + 1.96**2))


@pytest.mark.parametrize("k, n", [(0, 0), (1, 0), (-1, 5), (6, 5)])
def test_wilson_refuses_no_episodes_or_bad_counts(k, n):
    with pytest.raises(ValueError, match="wilson"):
        wilson(k, n)


def test_verdict_rule():
    assert verdict(0.01, 0.2) == "agrees"
    assert verdict(-0.2, -0.01) == "disagrees"
    assert verdict(-0.1, 0.1) == "inconclusive"
    assert verdict(0.0, 0.3) == "inconclusive"  # touching 0
    assert verdict(-0.3, 0.0) == "inconclusive"
    assert verdict(0.0, 0.0) == "inconclusive"
    assert verdict(-0.2, -0.01, claimed="lower") == "agrees"
    assert verdict(0.01, 0.2, claimed="lower") == "disagrees"
    with pytest.raises(ValueError):
        verdict(0.1, 0.2, claimed="bigger")
    with pytest.raises(ValueError):
        verdict(0.3, 0.2)


def test_clear_gain_over_three_seeds_agrees():
    """3 seeds x 100 pairs, a succeeds ~60% and b ~20%."""
    data = {s: pairs(100, a_only, b_only, both=10) for s, (a_only, b_only) in enumerate([(50, 10), (45, 8), (55, 12)])}
    d = paired_difference(data)
    assert [round(data[s][0].mean(), 2) for s in data] == [0.6, 0.55, 0.65]
    assert d.mean == pytest.approx((0.40 + 0.37 + 0.43) / 3)
    assert d.lo > 0.25 and d.hi < 0.55 and d.lo < d.mean < d.hi
    assert (d.n_pairs, d.n_seeds, d.mcnemar_p) == (300, 3, None)
    assert d.per_seed[1].a_rate == pytest.approx(0.55) and d.per_seed[1].diff == pytest.approx(0.37)
    assert d.verdict() == verdict(d.lo, d.hi) == "agrees"


def test_clear_loss_disagrees():
    data = {s: pairs(100, b_only, a_only, both=10) for s, (a_only, b_only) in enumerate([(50, 10), (45, 8), (55, 12)])}
    d = paired_difference(data)
    assert d.hi < -0.25
    assert d.verdict() == "disagrees"
    assert d.verdict(claimed="lower") == "agrees"


def test_equal_rates_are_inconclusive():
    data = {s: pairs(100, 20, 20, both=20) for s in range(3)}
    d = paired_difference(data)
    assert d.mean == 0.0 and d.lo < 0 < d.hi
    assert d.verdict() == "inconclusive"
    same = paired_difference({0: pairs(50, 0, 0, both=25)})  # no discordant pair: [0, 0]
    assert (same.mean, same.lo, same.hi, same.mcnemar_p) == (0.0, 0.0, 0.0, 1.0)
    assert same.verdict() == "inconclusive"


def test_tiny_sample_is_inconclusive():
    """5 pairs, a 60% against b 20%: a gain of 40 points that 5 episodes cannot show."""
    a = np.array([1, 1, 1, 0, 0], bool)
    b = np.array([1, 0, 0, 0, 0], bool)
    d = paired_difference({0: (a, b)})
    assert d.mean == pytest.approx(0.4) and d.lo <= 0
    assert d.verdict() == "inconclusive"
    assert d.mcnemar_p == pytest.approx(0.5)  # 2 discordant, both for a: 2 * (1/4)


def test_seeds_that_disagree_make_the_interval_include_zero():
    """Per seed the differences are +0.8, -0.4, +0.2 (100 pairs each): pooled as one sample of 300
    episodes the gain of 0.2 looks certain, but resampling the seeds shows that another seed could
    as well come out below 0."""
    data = {0: pairs(100, 85, 5), 1: pairs(100, 10, 50), 2: pairs(100, 30, 10)}
    pooled = {"all": (np.concatenate([a for a, _ in data.values()]), np.concatenate([b for _, b in data.values()]))}
    episodes_only = paired_difference(pooled)
    assert episodes_only.mean == pytest.approx(0.2) and episodes_only.lo > 0.1
    assert episodes_only.verdict() == "agrees"
    assert episodes_only.mcnemar_p < 1e-3
    d = paired_difference(data)
    assert [round(p.diff, 2) for p in d.per_seed.values()] == [0.8, -0.4, 0.2]
    assert d.mean == pytest.approx(0.2)
    assert d.lo < 0 < d.hi  # all three draws of seed 1 alone: 1/27 of the resamples at -0.4
    assert d.verdict() == "inconclusive"


def test_bootstrap_is_deterministic_and_fast():
    rng = np.random.default_rng(7)
    data = {s: (rng.random(250) < 0.5, rng.random(250) < 0.4) for s in range(4)}  # 1000 pairs
    t0 = time.perf_counter()
    first = paired_difference(data, n_boot=10000, rng_seed=3)
    seconds = time.perf_counter() - t0
    assert paired_difference(data, n_boot=10000, rng_seed=3) == first
    other = paired_difference(data, n_boot=10000, rng_seed=4)
    assert other.mean == first.mean and other.boot != first.boot  # the bootstrap's own interval moves with its seed
    assert seconds < 1.0, seconds
    one = {0: (rng.random(1000) < 0.5, rng.random(1000) < 0.4)}
    t0 = time.perf_counter()
    paired_difference(one)
    assert time.perf_counter() - t0 < 1.0


def test_single_seed_is_a_paired_bootstrap_with_mcnemar():
    a, b = pairs(40, 8, 2, both=10)
    d = paired_difference({0: (a, b)})
    assert d.mean == pytest.approx(0.15)
    assert d.discordance == pytest.approx(10 / 40)
    # the episode bootstrap's spread matches the paired difference's standard error
    se = math.sqrt((10 / 40 - 0.15**2) / 40)
    assert (d.hi - d.lo) / 2 == pytest.approx(1.96 * se, rel=0.15)
    assert d.mcnemar_p == pytest.approx(0.109375)


def test_mcnemar_exact_against_hand_values():
    # 8 pairs only a won, 2 only b: m = 10, 2 * (C(10,0) + C(10,1) + C(10,2)) / 2^10 = 112 / 1024
    assert mcnemar_exact_counts(8, 2) == pytest.approx(112 / 1024)
    assert mcnemar_exact_counts(2, 8) == mcnemar_exact_counts(8, 2)
    assert mcnemar_exact_counts(0, 0) == 1.0
    assert mcnemar_exact_counts(3, 3) == 1.0
    assert mcnemar_exact_counts(6, 0) == pytest.approx(2 / 64)
    a, b = pairs(30, 8, 2, both=5)
    assert mcnemar_exact(a, b) == pytest.approx(0.109375)


def test_minimum_detectable_difference():
    # (1.96 + 0.8416) * sqrt(0.5 / 300) = 0.1144
    assert minimum_detectable_difference(300, 3) == pytest.approx(0.1144, abs=1e-4)
    assert minimum_detectable_difference(300, 3, discordance=0.2) == pytest.approx(
        2.8016 * math.sqrt(0.2 / 300), rel=1e-4
    )
    assert minimum_detectable_difference(60, 3) == pytest.approx(0.2557, abs=1e-4)
    # seeds add their own spread: sqrt(0.5/300 + 0.05^2/3)
    assert minimum_detectable_difference(300, 3, seed_sd=0.05) == pytest.approx(
        2.8016 * math.sqrt(0.5 / 300 + 0.05**2 / 3), rel=1e-4
    )
    assert minimum_detectable_difference(1200, 3) < minimum_detectable_difference(300, 3)
    assert minimum_detectable_difference(300, 3, power=0.5) == pytest.approx(1.96 * math.sqrt(0.5 / 300), rel=1e-4)
    with pytest.raises(ValueError):
        minimum_detectable_difference(0, 1)


def episode(task: int, j: int, success: bool, offsets: dict | None = None, lost: bool = False, seed=None) -> dict:
    return {
        "task_index": task,
        "episode": j,
        "init_state_index": j,
        "seed": seed,
        "eaug_offsets": {} if lost else (offsets or {}),
        "success": success and not lost,
        "lost": lost,
    }


def test_pairing_by_episode_key():
    off = {"bowl_1": [0.01, -0.02], "plate_1": [0.0, 0.005]}
    a = [episode(0, 0, True, off, seed=5), episode(0, 1, True, seed=6), episode(1, 0, False, seed=7)]
    b = [episode(1, 0, True, seed=7), episode(0, 0, False, dict(reversed(off.items())), seed=5)]
    b.append(episode(0, 1, False, lost=True, seed=6))  # lost in b: not paired
    b.append(episode(2, 0, True, seed=8))  # only in b: not paired
    pa, pb = pair_outcomes(a, b)
    assert pa.tolist() == [True, False] and pb.tolist() == [False, True]  # (0, 0), (1, 0)
    # the key: seed, task, initial state, episode, offsets sorted by object and rounded
    assert episode_key(a[0]) == (5, 0, 0, 0, (("bowl_1", (0.01, -0.02)), ("plate_1", (0.0, 0.005))))
    noisy = {"plate_1": [1e-12, 0.005], "bowl_1": [0.01 + 1e-13, -0.02]}
    assert episode_key(episode(0, 0, True, noisy, seed=5)) == episode_key(a[0])


def test_pairing_refuses_other_offsets_or_states():
    a = [episode(0, 0, True, {"bowl_1": [0.01, 0.0]}, seed=5), episode(0, 1, True, {"bowl_1": [0.02, 0.0]}, seed=6)]
    b = [episode(0, 0, True, {"bowl_1": [0.01, 0.0]}, seed=5), episode(0, 1, False, {"bowl_1": [0.03, 0.0]}, seed=6)]
    with pytest.raises(
        ValueError, match=r"task 0, initial state 1, episode 1.*offsets of bowl_1 \[0.02, 0.0\] against"
    ):
        pair_outcomes(a, b)
    other_state = [dict(e, init_state_index=7) for e in a]
    with pytest.raises(ValueError, match="initial state 0 against 7"):
        pair_outcomes(a, other_state)
    with pytest.raises(ValueError, match="no episode in common"):
        pair_outcomes(a, [episode(3, 0, True)])
    with pytest.raises(ValueError, match="twice"):
        pair_outcomes(a + a[:1], a)
    with pytest.raises(ValueError, match="^seed 2: "):
        pairs_by_seed({1: a, 2: a}, {1: a, 2: b, 3: b})
    found = pairs_by_seed({1: a, 2: a}, {1: a, 3: b})  # shared seeds only
    assert list(found) == [1] and found[1][0].tolist() == [True, True]


def test_rate_summary():
    s = rate_summary({0: [True] * 8 + [False] * 12, 1: [True] * 12 + [False] * 8})
    assert (s.k, s.n, s.rate, s.per_seed) == (20, 40, 0.5, {0: (8, 20), 1: (12, 20)})
    assert (s.lo, s.hi) == pytest.approx(wilson(20, 40))
    assert s.seed_mean == pytest.approx(0.5)
    assert s.seed_lo < 0.4 and s.seed_hi > 0.6  # the seeds' spread on top of the episodes'
    one = rate_summary_from_counts({0: (0, 10)})
    assert (one.rate, one.lo, one.seed_lo, one.seed_hi) == (0.0, 0.0, None, None)
    assert one.hi == pytest.approx(0.2775, abs=1e-4)
    assert rate_summary_from_counts({0: (3, 10), 1: (5, 10)}) == rate_summary_from_counts({0: (3, 10), 1: (5, 10)})
    with pytest.raises(ValueError):
        rate_summary_from_counts({0: (1, 0)})


def test_few_one_way_discordant_pairs_the_bootstrap_is_optimistic_mcnemar_is_not():
    """The limitation paired_difference's docstring states, and why the report prints McNemar's p
    beside a single seed's interval: 4 of 20 pairs discordant, all for a."""
    d = paired_difference({0: pairs(20, 4, 0)})
    assert (d.lo, d.hi) == (0.05, 0.4) and d.verdict() == "agrees"
    assert d.mcnemar_p == pytest.approx(0.125)


def test_pairing_checks_the_start_digest_where_both_record_it():
    a = [dict(episode(0, 0, True), init_source="official", start_digest="aa")]
    assert pair_outcomes(a, [episode(0, 0, False)])[0].tolist() == [True]  # an older record: no digest
    with pytest.raises(ValueError, match="start_digest 'aa' against 'bb'"):
        pair_outcomes(a, [dict(a[0], start_digest="bb")])


def test_nested_difference_counts_a_seed_once_however_many_draws():
    """3 seeds x 4 draws x 100 pairs; each seed's draws agree with each other (+0.5, -0.1, +0.2),
    the seeds do not. As 12 independent cells the gain of 0.2 looks certain; drawn as 3 seeds, a
    resample of seed 1 alone (1/27 of them) sits at -0.1, so the interval reaches below 0."""
    per_seed = {0: (55, 5), 1: (10, 20), 2: (30, 10)}
    data = {s: {j: pairs(100, a_only, b_only) for j in range(4)} for s, (a_only, b_only) in per_seed.items()}
    flat = paired_difference({(s, j): data[s][j] for s in data for j in data[s]})
    assert flat.mean == pytest.approx(0.2) and flat.lo > 0.03 and flat.verdict() == "agrees"
    d = paired_difference_nested(data)
    assert d.mean == pytest.approx(0.2) and (d.n_pairs, d.n_seeds, d.mcnemar_p) == (1200, 3, None)
    assert d.lo < 0 < d.hi and d.verdict() == "inconclusive"
    assert d.per_seed[1, 3].diff == pytest.approx(-0.1) and len(d.per_seed) == 12
    assert paired_difference_nested(data) == d  # deterministic given rng_seed


def test_nested_difference_with_one_seed_is_the_bootstrap_over_its_draws():
    """One seed: the draws take the seeds' place, as in paired_difference (means equal, intervals
    close; the random streams differ). Draws of unequal size and unequal counts per seed are allowed."""
    data = {0: {j: pairs(100, a_only, b_only) for j, (a_only, b_only) in enumerate([(20, 10), (30, 5), (15, 12)])}}
    nested = paired_difference_nested(data)
    flat = paired_difference(data[0])
    assert nested.mean == pytest.approx(flat.mean) == pytest.approx((0.10 + 0.25 + 0.03) / 3)
    assert nested.lo == pytest.approx(flat.lo, abs=0.02) and nested.hi == pytest.approx(flat.hi, abs=0.02)
    ragged = paired_difference_nested({0: {0: pairs(50, 10, 0)}, 1: {0: pairs(80, 0, 8), 1: pairs(40, 4, 4)}})
    assert ragged.mean == pytest.approx((0.2 + (-0.1 + 0.0) / 2) / 2)
    assert ragged.lo < ragged.mean < ragged.hi
    one = paired_difference_nested({"s": {"d": pairs(20, 6, 1)}})
    assert one.mcnemar_p == pytest.approx(mcnemar_exact_counts(6, 1))


@pytest.mark.parametrize(
    "data, match",
    [
        ({}, "at least one seed"),
        ({0: {}}, "at least one draw"),
        ({0: {0: (np.ones(3, bool), np.ones(4, bool))}}, "seed 0 draw 0"),
        ({0: {1: (np.ones(0, bool), np.ones(0, bool))}}, "n >= 1"),
    ],
)
def test_nested_difference_refuses_empty_or_unpaired_input(data, match):
    with pytest.raises(ValueError, match=match):
        paired_difference_nested(data)


def test_t_quantile_matches_the_tables():
    for df, table in [(1, 12.7062), (2, 4.3027), (3, 3.1824), (4, 2.7764), (9, 2.2622), (30, 2.0423)]:
        assert t_quantile(0.975, df) == pytest.approx(table, abs=1e-4), df
    assert t_quantile(0.95, 5) == pytest.approx(2.0150, abs=1e-4)
    for bad in [(0.5, 3), (1.0, 3), (0.975, 0)]:
        with pytest.raises(ValueError, match="t_quantile"):
            t_quantile(*bad)


def test_few_seeds_widen_the_interval_to_students_t_over_the_seed_means():
    """3 seeds at +0.30, +0.05, +0.10 (200 pairs each): the percentile bootstrap over 3 seeds cannot
    reach past the seeds' own spread, and excludes 0; Student's t over the 3 seed means (t(0.975, 2) =
    4.30) is wider and reaches below 0, so the interval is t's and the verdict inconclusive. The same
    widening applies to the nested bootstrap over seeds and to a rate's interval over seeds; one seed
    keeps the bootstrap alone."""
    data = {0: pairs(200, 70, 10), 1: pairs(200, 30, 20), 2: pairs(200, 40, 20)}
    d = paired_difference(data)
    means = np.array([0.30, 0.05, 0.10])
    half = 4.3027 * means.std(ddof=1) / np.sqrt(3)
    assert d.t == pytest.approx((means.mean() - half, means.mean() + half), abs=1e-4)
    assert d.boot[0] > 0 and d.lo == d.t[0] < 0 and d.hi == max(d.boot[1], d.t[1]) and d.verdict() == "inconclusive"
    nested = paired_difference_nested({s: {0: p, 1: p} for s, p in data.items()})
    assert nested.t == pytest.approx(d.t) and nested.lo <= nested.t[0] and nested.verdict() == "inconclusive"
    one = paired_difference({0: data[0]})
    assert one.t is None and (one.lo, one.hi) == one.boot
    # a rate over seeds: 0.9, 0.5, 0.1 of 100 episodes each; t's interval, cut to [0, 1]
    r = rate_summary_from_counts({0: (90, 100), 1: (50, 100), 2: (10, 100)})
    assert (r.seed_lo, r.seed_hi) == (0.0, 1.0)
    # 2 seeds far apart: t(0.975, 1) = 12.7 reaches past -1 and +1; the interval stops there
    two = paired_difference({0: pairs(100, 60, 0), 1: pairs(100, 0, 30)})
    assert two.t[0] < -1 and two.t[1] > 1 and (two.lo, two.hi) == (-1.0, 1.0)
    # seeds that agree: the bootstrap is already the wider, and is kept
    same = paired_difference({s: pairs(200, 40, 20) for s in range(3)})
    assert same.t == pytest.approx((0.1, 0.1)) and (same.lo, same.hi) == same.boot


def test_coverage_script_measures_both_intervals():
    """results/interval_coverage.py (the simulation results/interval_coverage.md holds): every cell's
    reported interval contains the bootstrap's, so it covers at least as often; at 2 seeds with
    spread between them it covers more often."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "results" / "interval_coverage.py"
    cmd = [sys.executable, str(script), "--reps", "40", "--n-boot", "100", "--seeds", "2", "--draws", "1,2"]
    out = subprocess.run(cmd + ["--seed-sd", "0.15"], capture_output=True, text=True, check=True).stdout
    rows = [line.strip("|").split("|") for line in out.splitlines() if line.startswith("| 2 |")]
    assert len(rows) == 2, out
    for _, _, boot, reported, width in rows:
        assert 0 <= float(boot) <= float(reported) <= 1 and float(width) > 0
    assert sum(float(r[3]) for r in rows) > sum(float(r[2]) for r in rows), out
    bad = subprocess.run(cmd + ["--reps", "0"], capture_output=True, text=True)
    assert bad.returncode != 0 and "--reps 0" in bad.stderr
