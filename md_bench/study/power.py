"""Power of the paired comparison: whether this many seeds can see a 2x or a 4.2x speedup at all.

The per-seed log-ratios ``log(t_ref / t_arm)`` are modelled as normal with mean ``log(ratio)`` and sd
``sd`` (from the data, ``log_ratio_sd``, or given). The study's test is the Wilcoxon signed-rank test
(``paired.wilcoxon_p``); its power is approximated by the paired t-test's on the log-ratios, which has a
closed form (noncentral t) and so a well-defined "seeds for 80%". Under normality the Wilcoxon's asymptotic
relative efficiency is 3/pi (0.955), so it needs about 5% more seeds than the t-test; at few seeds it does
worse still, because its exact null distribution is coarse: with 5 pairs the smallest two-sided p is 1/16, so
it can never reject at 0.05. ``wilcoxon_power`` simulates the exact test so tables can show both.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from md_bench.study.paired import PairedResult

__all__ = [
    "POWER_RATIOS", "exact_log_ratios", "informative_log_ratios", "log_ratio_sd", "paired_t_power",
    "power_rows", "seeds_for_power", "wilcoxon_power",
]

#: Speedups the study's power is stated for: 2x, and the paper's "nearly 4.2x".
POWER_RATIOS = (2.0, 4.2)


def informative_log_ratios(result: PairedResult) -> np.ndarray:
    """The per-seed log-ratios of the pairs with at least one observed time: the pairs a test can use.

    A pair censored on both sides reads as log(h / h) = 0, the horizon over itself, not a measurement, and
    the Wilcoxon test drops it as a tie. Their count is the seed count the power is stated for.
    """
    return _log_ratios_of(result, {"exact", "ref_censored", "arm_censored"})


def exact_log_ratios(result: PairedResult) -> np.ndarray:
    """The per-seed log-ratios of the pairs where both times were observed: the ones that measure the spread.

    A one-sided bound is not a value of the log-ratio: times censored at the budget sit together at it, and
    taken at their bounds they shrink the spread and overstate the power (two pairs bounded at log(29/30)
    and log(30/30) gave "power 1.00 for 2x" at two seeds).
    """
    return _log_ratios_of(result, {"exact"})


def _log_ratios_of(result: PairedResult, kinds: set[str]) -> np.ndarray:
    """The per-seed log-ratios of the pairs whose kind (``PairedResult.kinds``) is one of ``kinds``."""
    kept = [v for v, kind in zip(result.log_ratios, result.kinds, strict=True) if kind in kinds]
    return np.asarray(kept, dtype=np.float64)


def log_ratio_sd(result: PairedResult) -> float:
    """Sample sd (ddof 1) of ``exact_log_ratios``; NaN under 2 such pairs."""
    values = exact_log_ratios(result)
    return float(np.std(values, ddof=1)) if values.size >= 2 else float("nan")


def paired_t_power(ratio: float, sd: float, n: int | np.ndarray, alpha: float = 0.05) -> float | np.ndarray:
    """Power of the two-sided paired t-test on log-ratios against a true speedup ``ratio``, ``n`` seeds."""
    n_arr = np.asarray(n, dtype=np.float64)
    if np.any(n_arr < 2) or not sd > 0 or not ratio > 0:
        raise ValueError("power needs at least 2 seeds, a positive sd and a positive ratio")
    df = n_arr - 1
    nc = abs(math.log(ratio)) * np.sqrt(n_arr) / sd  # the power is the same for a slowdown
    crit = stats.t.ppf(1 - alpha / 2, df)
    # scipy's far tail of the noncentral t can come back NaN where it is below 1e-100: it is 0
    power = stats.nct.sf(crit, df, nc) + np.nan_to_num(stats.nct.cdf(-crit, df, nc), nan=0.0)
    return float(power) if np.ndim(n) == 0 else power


def seeds_for_power(
    ratio: float, sd: float, target: float = 0.8, alpha: float = 0.05, max_seeds: int = 100_000
) -> int | None:
    """The fewest seeds (>= 2) where ``paired_t_power`` reaches ``target``; None past ``max_seeds``."""
    low = 2
    while low <= max_seeds:
        high = min(max(2 * low, 64), max_seeds)
        n = np.arange(low, high + 1)
        hit = np.nonzero(np.asarray(paired_t_power(ratio, sd, n, alpha)) >= target)[0]
        if hit.size:
            return int(n[hit[0]])
        low = high + 1
    return None


def wilcoxon_power(
    ratio: float, sd: float, n: int, alpha: float = 0.05, n_sim: int = 4000, seed: int = 0
) -> float:
    """Simulated power of the two-sided Wilcoxon test (exact up to 50 pairs) on normal log-ratios, no ties."""
    if n < 1 or not sd > 0 or not ratio > 0:
        raise ValueError("power needs at least 1 seed, a positive sd and a positive ratio")
    x = np.random.default_rng(seed).normal(math.log(ratio), sd, (n_sim, n))
    method = "exact" if n <= 50 else "asymptotic"
    return float(np.mean(stats.wilcoxon(x, axis=1, method=method).pvalue <= alpha))


def power_rows(
    sd: float, n: int, ratios: tuple[float, ...] = POWER_RATIOS, alpha: float = 0.05, target: float = 0.8
) -> list[dict[str, float | int | None]]:
    """Per speedup: t and simulated Wilcoxon power at ``n`` seeds, the seeds the t-test needs for ``target``.

    ``power_t`` is 0 under 2 seeds (no t-test).
    """
    return [
        {"ratio": r, "seeds": n, "sd": sd, "power_t": paired_t_power(r, sd, n, alpha) if n >= 2 else 0.0,
         "power_wilcoxon": wilcoxon_power(r, sd, n, alpha), "target": target,
         "seeds_for_target": seeds_for_power(r, sd, target, alpha)}
        for r in ratios
    ]
