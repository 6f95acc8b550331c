"""The statistics of an evaluation: success rates with their intervals, paired differences between
two arms (a model in one round against another round, row or model) with their intervals, the
verdict on a claimed ordering, and the smallest difference an episode count can detect.

numpy and the standard library only (no Prefect, no simulator): `seil report` and
results/intervals.py use it on the per-episode records of the evaluation JSONs.

- `wilson(k, n)`: the 95% Wilson score interval of k successes in n episodes.
- `episode_key`, `pair_outcomes`, `pairs_by_seed`: two arms' per-episode records paired by the
  episode's (seed, task_index, init_state_index, episode, E_aug offsets); a comparison is only
  made on identical (initial state, offsets), and lost episodes are left out.
- `paired_difference(pairs_by_seed)`: the mean over seeds of each seed's mean difference a - b and
  its 95% interval by a hierarchical bootstrap (seeds, then the paired episodes within each seed),
  widened to Student's t over the seed means where that is wider (few seeds);
  `mcnemar_exact` the exact two-sided McNemar p of one seed's pairs.
- `verdict(lo, hi)`: agrees / disagrees / inconclusive from an interval.
- `minimum_detectable_difference(n_pairs, n_seeds)`: the smallest difference a two-sided test of
  the paired difference detects with the given power.
- `rate_summary` / `rate_summary_from_counts`: k, n, rate and Wilson interval of the pooled
  episodes, and over several seeds the mean over seeds with its bootstrap-over-seeds-then-episodes
  interval.

Rates and differences are fractions (0.25, not 25 %).
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

Z95 = 1.96
VERDICTS = ("agrees", "inconclusive", "disagrees")
# Where both arms' records hold them (evaluations written since the run manifest), these must agree
# too: where the initial state came from and its digest before E_aug (seil_core/evaluate.py).
OPTIONAL_IDENTITY = ("init_source", "start_digest")
OFFSET_DECIMALS = 9  # offsets are compared at 1e-9 m: far below any physical difference, above float noise
_ROUND = 12  # bootstrap means are rounded to 12 decimals, so a mean that is exactly 0 is not 1e-17


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of k successes in n trials (95 % with z = 1.96):

        centre = (p + z²/2n) / (1 + z²/n),  half = z / (1 + z²/n) * sqrt(p(1-p)/n + z²/4n²),  p = k/n

    (lo, hi) = (centre - half, centre + half), clipped to [0, 1]. k = 0 gives lo = 0 and
    hi = z² / (n + z²). Raises ValueError for n <= 0 or k outside 0..n."""
    if n <= 0:
        raise ValueError(f"wilson: no trials (n = {n}); an interval needs at least one episode")
    if not 0 <= k <= n:
        raise ValueError(f"wilson: k = {k} successes is not within 0..n = {n}")
    p = k / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


# ---- pairing ----------------------------------------------------------------------------------


def _offsets(offsets: Mapping | None) -> tuple:
    """E_aug offsets {object: [dx, dy]} in a canonical form: sorted by object, rounded to 1e-9."""
    return tuple(
        sorted((str(name), tuple(round(float(x), OFFSET_DECIMALS) for x in xy)) for name, xy in (offsets or {}).items())
    )


def episode_key(record: Mapping) -> tuple:
    """An evaluation episode's identity, (seed, task_index, init_state_index, episode, offsets): the
    E_aug seed (None in the official view), the task, the initial state it started from, its number
    within the task, and its E_aug offsets in canonical form (sorted by object, rounded to 1e-9)."""
    return (
        record.get("seed"),
        int(record["task_index"]),
        int(record["init_state_index"]),
        int(record["episode"]),
        _offsets(record.get("eaug_offsets")),
    )


def _describe(key: tuple) -> str:
    seed, task, state, episode, offsets = key
    return f"(seed {seed}, task {task}, initial state {state}, episode {episode}, {len(offsets)} offsets)"


def _difference(ka: tuple, kb: tuple) -> str:
    """What differs between two keys of the same (task, episode): the E_aug seed, the initial state
    or the first object whose offsets differ."""
    parts = []
    if ka[0] != kb[0]:
        parts.append(f"E_aug seed {ka[0]} against {kb[0]}")
    if ka[2] != kb[2]:
        parts.append(f"initial state {ka[2]} against {kb[2]}")
    if ka[4] != kb[4]:
        oa, ob = dict(ka[4]), dict(kb[4])
        name = next(n for n in sorted(oa.keys() | ob.keys()) if oa.get(n) != ob.get(n))
        shown = ["none" if o.get(name) is None else list(o[name]) for o in (oa, ob)]
        parts.append(f"offsets of {name} {shown[0]} against {shown[1]}")
    return ", ".join(parts)


def _by_slot(records: Sequence[Mapping], arm: str) -> dict[tuple[int, int], tuple[tuple, bool, dict]]:
    """The arm's episodes that were not lost, by (task_index, episode): (key, success, the
    optional identity fields it records)."""
    out: dict[tuple[int, int], tuple[tuple, bool, dict]] = {}
    for r in records:
        if r.get("lost"):
            continue
        key = episode_key(r)
        slot = (key[1], key[3])
        if slot in out:
            raise ValueError(f"the {arm} arm has task {slot[0]}, episode {slot[1]} twice: {_describe(key)}")
        out[slot] = (key, bool(r["success"]), {f: r[f] for f in OPTIONAL_IDENTITY if r.get(f) is not None})
    return out


def pair_outcomes(a: Sequence[Mapping], b: Sequence[Mapping]) -> tuple[np.ndarray, np.ndarray]:
    """Two arms' per-episode records (one seed) as paired outcomes (a_success, b_success), bool
    arrays in (task_index, episode) order.

    An episode (task_index, episode) is paired when both arms have it and neither lost it (a worker
    crash: no outcome of the policy). Where both arms have it, its whole key (`episode_key`: seed,
    initial state, offsets) must be the same, and so must `init_source` and `start_digest` where
    both records hold them: a comparison is only made on identical (initial state, offsets), so a
    difference raises ValueError naming the first such episode, as does no episode in common (the
    arms describe different episodes)."""
    sa, sb = _by_slot(a, "first"), _by_slot(b, "second")
    common = sorted(sa.keys() & sb.keys())
    for slot in common:
        (ka, _, xa), (kb, _, xb) = sa[slot], sb[slot]
        other = [
            f"{f} {xa[f]!r} against {xb[f]!r}" for f in OPTIONAL_IDENTITY if f in xa and f in xb and xa[f] != xb[f]
        ]
        if ka != kb or other:
            raise ValueError(
                f"episode {_describe(ka)} of the first arm is not the same episode in the second: "
                f"{', '.join(filter(None, [_difference(ka, kb), *other]))}; "
                "a paired comparison needs identical (initial state, offsets)"
            )
    if not common and sa and sb:
        first_a, first_b = min(sa), min(sb)
        raise ValueError(
            f"the arms have no episode in common: the first has {_describe(sa[first_a][0])}, ..., "
            f"the second {_describe(sb[first_b][0])}, ..."
        )
    return (
        np.array([sa[s][1] for s in common], dtype=bool),
        np.array([sb[s][1] for s in common], dtype=bool),
    )


def pairs_by_seed(
    a: Mapping[Hashable, Sequence[Mapping]], b: Mapping[Hashable, Sequence[Mapping]]
) -> dict[Hashable, tuple[np.ndarray, np.ndarray]]:
    """`pair_outcomes` per seed, over the seeds both arms have (a seed with no pair is left out);
    a ValueError names the seed. Keys in sorted order."""
    out = {}
    for seed in sorted(a.keys() & b.keys()):
        try:
            pa, pb = pair_outcomes(a[seed], b[seed])
        except ValueError as e:
            raise ValueError(f"seed {seed}: {e}") from e
        if len(pa):
            out[seed] = (pa, pb)
    return out


# ---- bootstrap --------------------------------------------------------------------------------


def _hierarchical_means(counts: np.ndarray, values: np.ndarray, n_boot: int, rng_seed: int) -> np.ndarray:
    """`n_boot` two-stage bootstrap replicates of the mean over seeds of each seed's mean.

    `counts` (S, K): how many of seed s's episodes took value `values[k]`. A replicate draws S seeds
    with replacement, then for each drawn seed its n_s episodes with replacement, and averages the
    drawn seeds' means with equal weight. Resampling n_s episodes with replacement from a seed whose
    outcomes take K values is drawing their counts from Multinomial(n_s, counts_s / n_s), which is
    what is done: exact, and vectorised over replicates."""
    counts = np.asarray(counts, dtype=np.int64)
    values = np.asarray(values, dtype=float)
    n = counts.sum(axis=1)
    if counts.ndim != 2 or len(counts) == 0 or (n <= 0).any():
        raise ValueError("bootstrap: every seed needs at least one episode")
    rng = np.random.default_rng(rng_seed)
    seeds = rng.integers(0, len(counts), size=(n_boot, len(counts)))
    drawn = rng.multinomial(n[seeds], counts[seeds] / n[seeds][..., None])  # (n_boot, S, K)
    return np.round((drawn @ values / n[seeds]).mean(axis=1), _ROUND)


def _percentile(replicates: np.ndarray, level: float) -> tuple[float, float]:
    """The percentile interval: the replicates' (1 - level)/2 quantile rounded down to a replicate
    and the (1 + level)/2 one rounded up (no interpolation between replicates, so an end is a value
    the bootstrap took, and an interval whose tail holds a 0 touches 0)."""
    tail = (1 - level) / 2
    lo = np.quantile(replicates, tail, method="lower")
    hi = np.quantile(replicates, 1 - tail, method="higher")
    return float(np.round(lo, _ROUND)), float(np.round(hi, _ROUND))


def t_quantile(q: float, df: int) -> float:
    """The q quantile (0.5 < q < 1) of Student's t with `df` >= 1 degrees of freedom (the standard
    library and numpy only): the CDF is 1/2 + the integral of the density from 0, by Simpson's rule
    on 4000 intervals, inverted by bisection. Accurate to ~1e-6 (t(0.975, 2) = 4.3027)."""
    if not 0.5 < q < 1 or df < 1:
        raise ValueError(f"t_quantile: q = {q}, df = {df}; need 0.5 < q < 1 and df >= 1")
    c = math.exp(math.lgamma((df + 1) / 2) - math.lgamma(df / 2)) / math.sqrt(df * math.pi)

    def cdf(x: float) -> float:
        u = np.linspace(0.0, x, 4001)
        f = c * (1 + u * u / df) ** (-(df + 1) / 2)
        w = np.ones(4001)
        w[1:-1:2], w[2:-1:2] = 4, 2
        return 0.5 + float(f @ w) * x / (3 * 4000)

    lo, hi = 0.0, 1.0
    while cdf(hi) < q:
        lo, hi = hi, 2 * hi
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if cdf(mid) < q else (lo, mid)
    return (lo + hi) / 2


def _seed_t(unit_means: Sequence[float], level: float) -> tuple[float, float] | None:
    """Student's t interval of the mean of the top-level units' means (seeds; a single seed's draws):
    mean -/+ t((1 + level)/2, U - 1) * sd / sqrt(U), None for fewer than 2 units. With few units the
    percentile bootstrap over them is too narrow (its seed stage can only reshuffle the U values it
    has: at 3 seeds a nominal 95% interval covered ~80-85% in a simulation with spread between seeds
    and draws); the t interval over the unit means does not lean on U being large."""
    m = np.asarray(unit_means, dtype=float)
    if len(m) < 2:
        return None
    half = t_quantile((1 + level) / 2, len(m) - 1) * float(m.std(ddof=1)) / math.sqrt(len(m))
    mean = float(m.mean())
    return round(mean - half, _ROUND), round(mean + half, _ROUND)


def _envelope(
    boot: tuple[float, float], t: tuple[float, float] | None, bounds: tuple[float, float] = (-1.0, 1.0)
) -> tuple[float, float]:
    """The wider of the bootstrap and t intervals: the lower of the two lower ends, the higher of
    the two upper ends (the bootstrap alone where there is no t interval), within `bounds` (a
    difference of two rates lies in [-1, 1]; t over 2 seeds, t(0.975, 1) = 12.7, can reach past it)."""
    if t is None:
        return boot
    return max(bounds[0], min(boot[0], t[0])), min(bounds[1], max(boot[1], t[1]))


def mcnemar_exact(a: Sequence[bool] | np.ndarray, b: Sequence[bool] | np.ndarray) -> float:
    """Exact two-sided McNemar p of paired outcomes (one seed): with n01 = #(a and not b), n10 =
    #(b and not a) and m = n01 + n10 the discordant pairs, under "no difference" n01 ~ Binomial(m,
    1/2), so p = min(1, 2 * sum_{i <= min(n01, n10)} C(m, i) / 2^m); p = 1 without discordant pairs."""
    a, b = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    if a.shape != b.shape:
        raise ValueError(f"mcnemar_exact: {a.shape} outcomes against {b.shape}")
    return mcnemar_exact_counts(int((a & ~b).sum()), int((b & ~a).sum()))


def mcnemar_exact_counts(a_only: int, b_only: int) -> float:
    """`mcnemar_exact` from the discordant counts: a_only pairs where only a succeeded, b_only
    where only b did."""
    m = a_only + b_only
    if m == 0:
        return 1.0
    tail = sum(math.comb(m, i) for i in range(min(a_only, b_only) + 1))
    return min(1.0, 2 * tail / 2**m)


@dataclass(frozen=True)
class SeedPairs:
    """One seed's paired outcomes: n pairs, a's and b's rates over them, diff = a_rate - b_rate,
    a_only / b_only: the discordant pairs (only a, only b succeeded)."""

    n: int
    a_rate: float
    b_rate: float
    diff: float
    a_only: int
    b_only: int


@dataclass(frozen=True)
class PairedDifference:
    """a - b over paired episodes: `mean` the mean over seeds of each seed's mean difference (equal
    weight per seed), [lo, hi] its interval (`paired_difference`: the wider of the hierarchical
    bootstrap's percentile interval `boot` and Student's t over the seeds' means `t`), `n_pairs` and
    `n_seeds` what it rests on, `per_seed` each seed's `SeedPairs` (seed order), `discordance` the
    share of all pairs where a and b differ, `mcnemar_p` the exact McNemar p (one seed only, else
    None)."""

    mean: float
    lo: float
    hi: float
    n_pairs: int
    n_seeds: int
    per_seed: dict
    discordance: float
    mcnemar_p: float | None
    level: float = 0.95
    boot: tuple[float, float] | None = None  # the bootstrap's own percentile interval
    t: tuple[float, float] | None = None  # Student's t over the seeds' means (None for one seed)

    def verdict(self, claimed: str = "higher") -> str:
        return verdict(self.lo, self.hi, claimed)


def paired_difference(
    pairs_by_seed: Mapping[Hashable, tuple[Sequence[bool] | np.ndarray, Sequence[bool] | np.ndarray]],
    n_boot: int = 10000,
    rng_seed: int = 0,
    level: float = 0.95,
) -> PairedDifference:
    """The paired difference a - b of {seed: (a outcomes, b outcomes)} (bool arrays, pair i of a
    seed is one episode run by both arms):

        d_si = a_si - b_si in {-1, 0, +1},   D_s = mean_i d_si,   mean = (1/S) * sum_s D_s

    Interval: the percentile interval (2.5 %, 97.5 % at level 0.95, `_percentile`) of `n_boot`
    replicates of a hierarchical (two-stage) bootstrap: draw S seeds with replacement, then within
    each drawn seed draw its n_s pairs with replacement, and average the drawn seeds' mean
    differences with equal weight. The seed stage carries the spread between seeds (training seeds,
    and where seeds choose them, the demos), the episode stage the binomial noise within one. With
    two or more seeds the interval is widened to Student's t interval over the S seed means D_s
    where that is wider (`_seed_t`, `_envelope`): a percentile bootstrap over 2-5 seeds covers the
    true difference less often than its nominal level (~80-85% at 3 seeds in a simulation). With
    one seed it is the paired bootstrap over episodes; `mcnemar_p` then holds the exact McNemar p as
    well. Deterministic given `rng_seed`. Note: the percentile bootstrap is optimistic with very few
    discordant pairs (a seed whose 4 discordant pairs of 20 all go one way gives an interval above 0
    though McNemar's p is 0.125); the report prints both for one seed."""
    if not pairs_by_seed:
        raise ValueError("paired_difference: no seed with paired episodes")
    per_seed, counts = {}, []
    for seed, (a, b) in pairs_by_seed.items():
        a, b = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
        if a.shape != b.shape or a.ndim != 1 or not len(a):
            raise ValueError(f"paired_difference: seed {seed}: {a.shape} against {b.shape} outcomes; need n >= 1 pairs")
        a_only, b_only = int((a & ~b).sum()), int((b & ~a).sum())
        n = len(a)
        per_seed[seed] = SeedPairs(n, float(a.mean()), float(b.mean()), (a_only - b_only) / n, a_only, b_only)
        counts.append((b_only, n - a_only - b_only, a_only))
    replicates = _hierarchical_means(np.array(counts), np.array([-1.0, 0.0, 1.0]), n_boot, rng_seed)
    boot = _percentile(replicates, level)
    t = _seed_t([s.diff for s in per_seed.values()], level)
    lo, hi = _envelope(boot, t)
    n_pairs = sum(s.n for s in per_seed.values())
    only = next(iter(per_seed.values()))
    return PairedDifference(
        mean=round(float(np.mean([s.diff for s in per_seed.values()])), _ROUND),
        lo=lo,
        hi=hi,
        boot=boot,
        t=t,
        n_pairs=n_pairs,
        n_seeds=len(per_seed),
        per_seed=per_seed,
        discordance=sum(s.a_only + s.b_only for s in per_seed.values()) / n_pairs,
        mcnemar_p=mcnemar_exact_counts(only.a_only, only.b_only) if len(per_seed) == 1 else None,
        level=level,
    )


def paired_difference_nested(
    pairs_by_seed_draw: Mapping[
        Hashable, Mapping[Hashable, tuple[Sequence[bool] | np.ndarray, Sequence[bool] | np.ndarray]]
    ],
    n_boot: int = 10000,
    rng_seed: int = 0,
    level: float = 0.95,
) -> PairedDifference:
    """`paired_difference` with draws nested in seeds: {seed: {draw: (a outcomes, b outcomes)}}, where
    a seed fixes what its draws share (the demo set, the run's harvest) and a draw is one training
    seed of both arms on it (results/diagnose_pool.py):

        D_sj = mean_i d_sij,   D_s = mean_j D_sj,   mean = (1/S) * sum_s D_s

    Interval: a three-stage bootstrap: draw S seeds with replacement, then within each drawn seed
    its J_s draws with replacement, then within each drawn draw its pairs with replacement; equal
    weight per seed, and per draw within a seed. Pooling the (seed, draw) cells as if they were S * J
    independent seeds would count a seed's demo set J times and narrow the interval. `per_seed` holds
    each (seed, draw) cell's `SeedPairs`; `n_seeds` is S; `mcnemar_p` only for one seed with one draw.
    With few seeds (3) the seed stage is coarse: the bootstrap cannot reach beyond the seeds' own
    spread, so, as in `paired_difference`, the interval is widened to Student's t over the seeds'
    means D_s where that is wider (over one seed's draws D_sj where there is one seed). With one seed
    the interval is conditional on that seed's demos and harvest: it says nothing of another demo set."""
    if not pairs_by_seed_draw or any(not draws for draws in pairs_by_seed_draw.values()):
        raise ValueError("paired_difference_nested: need at least one seed, and at least one draw in every seed")
    cells, counts = {}, []
    for seed, draws in pairs_by_seed_draw.items():
        row = []
        for draw, (a, b) in draws.items():
            a, b = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
            if a.shape != b.shape or a.ndim != 1 or not len(a):
                raise ValueError(
                    f"paired_difference_nested: seed {seed} draw {draw}: {a.shape} against {b.shape} "
                    "outcomes; need n >= 1 pairs"
                )
            a_only, b_only = int((a & ~b).sum()), int((b & ~a).sum())
            n = len(a)
            cells[seed, draw] = SeedPairs(n, float(a.mean()), float(b.mean()), (a_only - b_only) / n, a_only, b_only)
            row.append((b_only, n - a_only - b_only, a_only))
        counts.append(row)
    S, J = len(counts), np.array([len(r) for r in counts])
    padded = np.zeros((S, J.max(), 3), dtype=np.int64)
    padded[..., 1] = 1  # an unused slot: one tied pair, masked out below
    for s, row in enumerate(counts):
        padded[s, : len(row)] = row
    rng = np.random.default_rng(rng_seed)
    seeds = rng.integers(0, S, size=(n_boot, S))  # (B, S)
    Js = J[seeds]  # (B, S)
    draws = np.floor(rng.random((n_boot, S, J.max())) * Js[..., None]).astype(np.int64)  # (B, S, Jmax)
    used = np.arange(J.max())[None, None, :] < Js[..., None]
    c = padded[seeds[..., None], draws]  # (B, S, Jmax, 3)
    n = c.sum(axis=-1)
    drawn = rng.multinomial(n, c / n[..., None])
    d = drawn @ np.array([-1.0, 0.0, 1.0]) / n  # (B, S, Jmax)
    replicates = np.round(((d * used).sum(axis=-1) / Js).mean(axis=1), _ROUND)
    boot = _percentile(replicates, level)
    n_pairs = sum(c.n for c in cells.values())
    per_seed_means = [
        np.mean([cells[seed, draw].diff for draw in draws_]) for seed, draws_ in pairs_by_seed_draw.items()
    ]
    if S > 1:
        t = _seed_t(per_seed_means, level)
    else:  # one seed: its draws are the top level, as in paired_difference with the draws for seeds
        ((seed0, draws0),) = pairs_by_seed_draw.items()
        t = _seed_t([cells[seed0, draw].diff for draw in draws0], level)
    lo, hi = _envelope(boot, t)
    only = next(iter(cells.values()))
    return PairedDifference(
        mean=round(float(np.mean(per_seed_means)), _ROUND),
        lo=lo,
        hi=hi,
        boot=boot,
        t=t,
        n_pairs=n_pairs,
        n_seeds=S,
        per_seed=cells,
        discordance=sum(c.a_only + c.b_only for c in cells.values()) / n_pairs,
        mcnemar_p=mcnemar_exact_counts(only.a_only, only.b_only) if len(cells) == 1 else None,
        level=level,
    )


def verdict(lo: float, hi: float, claimed: str = "higher") -> str:
    """The verdict on a claim that a is `claimed` ("higher" or "lower") than b, from the interval
    [lo, hi] of a - b: "agrees" only when the interval excludes 0 in the claimed direction (lo > 0
    for higher), "disagrees" when it excludes 0 the other way (hi < 0 for higher), "inconclusive"
    otherwise; an interval touching 0 is inconclusive."""
    if claimed not in ("higher", "lower"):
        raise ValueError(f"verdict: claimed must be 'higher' or 'lower', not {claimed!r}")
    if lo > hi:
        raise ValueError(f"verdict: interval [{lo}, {hi}] has lo > hi")
    if claimed == "lower":
        lo, hi = -hi, -lo
    return "agrees" if lo > 0 else "disagrees" if hi < 0 else "inconclusive"


def minimum_detectable_difference(
    n_pairs: int,
    n_seeds: int = 1,
    discordance: float = 0.5,
    seed_sd: float = 0.0,
    alpha: float = 0.05,
    power: float = 0.8,
) -> float:
    """The smallest true difference a - b that a two-sided level-`alpha` test of the paired
    difference detects with probability `power`, by the normal approximation:

        MDE = (z_{1-alpha/2} + z_{power}) * sqrt(p_d / N + seed_sd² / S)

    N = `n_pairs` paired episodes over S = `n_seeds` seeds (equal weight per seed), p_d =
    `discordance` the share of pairs where the arms' outcomes differ (the variance of one pair's
    difference d in {-1, 0, +1} is p_d - delta², ~ p_d for small delta), `seed_sd` the standard
    deviation between seeds of the true per-seed difference (0: seeds add no spread of their own).
    At alpha 0.05 and power 0.8, z's sum to 2.80. The default p_d = 0.5 is the most that two
    independent arms of equal rate discord (p_d = 2p(1 - p) <= 1/2, at p = 1/2): arms evaluated on
    the same states are positively correlated and discord less; arms whose rates differ a lot
    discord more (p_d >= |difference|). N = 300, p_d = 0.5: 0.114 (11.4 points); N = 60: 0.256."""
    if n_pairs <= 0 or n_seeds <= 0:
        raise ValueError(f"minimum_detectable_difference: n_pairs = {n_pairs}, n_seeds = {n_seeds}; need >= 1")
    z = NormalDist().inv_cdf(1 - alpha / 2) + NormalDist().inv_cdf(power)
    return z * math.sqrt(discordance / n_pairs + seed_sd**2 / n_seeds)


# ---- rates ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RateSummary:
    """A success rate: `k` successes in `n` episodes pooled over seeds, `rate` = k / n and [lo, hi]
    its Wilson interval; `per_seed` {seed: (k_s, n_s)}; `seed_mean` the mean over seeds of k_s / n_s
    and [seed_lo, seed_hi] its interval (hierarchical bootstrap, seeds then episodes within them,
    widened to Student's t over the seeds' rates where that is wider; None for one seed, where the
    Wilson interval is the one to use)."""

    k: int
    n: int
    rate: float
    lo: float
    hi: float
    per_seed: dict
    seed_mean: float
    seed_lo: float | None
    seed_hi: float | None


def rate_summary_from_counts(
    counts_by_seed: Mapping[Hashable, tuple[int, int]], n_boot: int = 10000, rng_seed: int = 0, z: float = Z95
) -> RateSummary:
    """`RateSummary` of {seed: (successes, episodes)}: the pooled k / n with its Wilson interval,
    and over two or more seeds the mean over seeds with the percentile interval of a hierarchical
    bootstrap (draw seeds with replacement, then each drawn seed's episodes with replacement),
    widened to Student's t over the seeds' rates where that is wider, within [0, 1]
    (`paired_difference` says why)."""
    if not counts_by_seed:
        raise ValueError("rate_summary: no seed")
    per_seed = {s: (int(k), int(n)) for s, (k, n) in counts_by_seed.items()}
    for s, (k, n) in per_seed.items():
        if n <= 0 or not 0 <= k <= n:
            raise ValueError(f"rate_summary: seed {s}: {k} successes in {n} episodes")
    k = sum(k for k, _ in per_seed.values())
    n = sum(n for _, n in per_seed.values())
    lo, hi = wilson(k, n, z)
    seed_lo = seed_hi = None
    if len(per_seed) > 1:
        counts = np.array([(n_s - k_s, k_s) for k_s, n_s in per_seed.values()])
        boot = _percentile(_hierarchical_means(counts, np.array([0.0, 1.0]), n_boot, rng_seed), 0.95)
        seed_lo, seed_hi = _envelope(boot, _seed_t([k_s / n_s for k_s, n_s in per_seed.values()], 0.95), (0.0, 1.0))
    return RateSummary(
        k=k,
        n=n,
        rate=k / n,
        lo=lo,
        hi=hi,
        per_seed=per_seed,
        seed_mean=float(np.mean([k_s / n_s for k_s, n_s in per_seed.values()])),
        seed_lo=seed_lo,
        seed_hi=seed_hi,
    )


def rate_summary(
    outcomes_by_seed: Mapping[Hashable, Sequence[bool] | np.ndarray], n_boot: int = 10000, rng_seed: int = 0
) -> RateSummary:
    """`rate_summary_from_counts` of {seed: episode outcomes (bools)}."""
    return rate_summary_from_counts(
        {s: (int(np.sum(np.asarray(o, dtype=bool))), len(o)) for s, o in outcomes_by_seed.items()}, n_boot, rng_seed
    )
