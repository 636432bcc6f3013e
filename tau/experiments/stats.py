"""The statistics of the study tables: success over trials (Wilson interval) and over training seeds (mean ± std).

A study row is one configuration trained with several seeds; each seed's policy is evaluated on the
same held-out trials. Two kinds of spread are reported, as they answer different questions:
- over seeds: mean ± sample standard deviation (ddof = 1) of the per-seed success rates, the spread
  a new training run would show;
- over trials: the 95 % Wilson score interval of the pooled successes k of n = seeds × trials
  (Wilson 1927; Agresti & Coull 1998), the uncertainty of the rate on these trials. Wilson rather
  than the normal interval because rates here are often 0 % or 100 %, where the normal one collapses.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion, as fractions in [0, 1]."""
    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(f"wilson_interval: successes={successes}, trials={trials}; expected 0 <= k <= n, n >= 1")
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass(frozen=True)
class Rate:
    """A success rate of one stage of one task for one row: per seed and pooled (percent)."""

    per_seed: tuple[float, ...]  # % per training seed
    successes: int  # pooled over seeds and trials
    trials: int

    @property
    def mean(self) -> float:
        return sum(self.per_seed) / len(self.per_seed)

    @property
    def std(self) -> float:
        """Sample standard deviation over seeds (0 with one seed)."""
        n = len(self.per_seed)
        if n < 2:
            return 0.0
        m = self.mean
        return math.sqrt(sum((x - m) ** 2 for x in self.per_seed) / (n - 1))

    @property
    def interval(self) -> tuple[float, float]:
        """95 % Wilson interval of the pooled rate, in percent."""
        lo, hi = wilson_interval(self.successes, self.trials)
        return 100.0 * lo, 100.0 * hi

    def as_dict(self) -> dict:
        lo, hi = self.interval
        return {
            "mean": round(self.mean, 2),
            "std": round(self.std, 2),
            "per_seed": [round(x, 2) for x in self.per_seed],
            "successes": self.successes,
            "trials": self.trials,
            "wilson95": [round(lo, 1), round(hi, 1)],
        }


def combine(per_seed_counts: Sequence[tuple[int, int]]) -> Rate:
    """(successes, trials) per seed -> Rate."""
    if not per_seed_counts:
        raise ValueError("combine: no seed")
    for k, n in per_seed_counts:
        if n < 1 or not 0 <= k <= n:
            raise ValueError(f"combine: a seed has successes={k}, trials={n}; expected 0 <= k <= n, n >= 1")
    return Rate(
        per_seed=tuple(100.0 * k / n for k, n in per_seed_counts),
        successes=sum(k for k, _ in per_seed_counts),
        trials=sum(n for _, n in per_seed_counts),
    )


def average_rate(rates: Sequence[Rate]) -> Rate:
    """The paper's "Avg." over tasks: per seed the mean of the tasks' rates; pooled counts summed."""
    seeds = {len(r.per_seed) for r in rates}
    if len(seeds) != 1:
        raise ValueError(f"average_rate: the tasks have different seed counts {sorted(seeds)}")
    n = seeds.pop()
    per_seed = tuple(sum(r.per_seed[i] for r in rates) / len(rates) for i in range(n))
    return Rate(per_seed, sum(r.successes for r in rates), sum(r.trials for r in rates))
