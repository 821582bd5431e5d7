"""Power of the declared verdict at this design: censoring at the budget, the 1k evaluation grid, Holm.

``power.py`` states power from the spread of pairs with both times observed. On the primary metrics of the
mech ladder that spread does not exist: DreamerV3 rarely reaches a ring reliably within the budget, so most
pairs are bounds and the power cells read n/a. What a reader still needs is what this design could see:
if an arm were truly 2x (or 4.2x) faster, how often would the declared rule (``ladder.verdict``) say
"arm faster" at n pairs?

The answer needs a model of the times beyond the budget, so it is stated with its assumptions:

- log time is normal, with a mean per arm and one sd shared by the arms, fitted by maximum likelihood with
  censoring at the budget (``censored_lognormal_fit``; the 1k grid is ignored in the fit); the simulation
  draws the reference's times from its mean and that sd;
- the arm's log time is the reference's (same seed) minus log(ratio) plus normal noise of sd
  ``pair_sd`` (the per-seed spread of log-ratios, stated for a range rather than estimated);
- each time is rounded up to the evaluation grid and censored at the budget, as ``reach.reliable_reach``
  reads it; a pair censored on both sides is a tie;
- the arm is declared faster when its two-sided Wilcoxon p is under alpha / m (Holm over m arms with the
  other arms null: the strictest step) and its median log-ratio is positive and cannot be moved by the pairs
  where only the arm is censored (``ladder.verdict``'s rule, vectorised here).

Nothing here imports torch.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from functools import lru_cache

import numpy as np
import pandas as pd
from scipy import optimize, stats

from md_bench.study.ladder import PRIMARY_METRICS, holm_families, metric_times
from md_bench.study.paired import Time, paired_log_ratios, wilcoxon_p

__all__ = ["DESIGN_POWER_COLUMNS", "MAX_SIMS", "PAIR_COUNTS", "PAIR_SDS", "censored_lognormal_fit",
           "design_power", "design_power_markdown", "design_power_rows", "ladder_design_power",
           "observed_pair_sd", "signflip_p"]

DESIGN_POWER_COLUMNS = ("metric", "ratio", "pair_sd", "pairs", "holm_arms", "ref_runs", "ref_observed",
                        "ref_fit_median", "ref_fit_sd", "observed_pair_sd", "observed_pairs", "power", "sims")
#: Per-seed spreads of log-ratios the power is stated at; beside them the table gives the spread observed
#: between arms that both reach (``observed_pair_sd``: 0.34 over 5 pairs for ring 2 at seeds 0-5).
PAIR_SDS = (0.25, 0.5, 1.0)
#: Pair counts the power is stated at besides the ladder's own: issue 25's 10 seeds per arm, and twice that.
PAIR_COUNTS = (10, 20)
#: Simulated studies per cell at most (a standard error of at most 0.011 on a power).
MAX_SIMS = 2000
#: The largest pair count the sign flips are enumerated for (2^13 of them); above it, scipy's test.
_ENUMERATED = 13


@lru_cache(maxsize=_ENUMERATED + 1)
def _sign_patterns(n: int) -> np.ndarray:
    """Every 0/1 vector of length n (2^n rows): which pairs are positive."""
    return np.array(list(itertools.product((0.0, 1.0), repeat=n)), dtype=np.float64)


def signflip_p(values: np.ndarray) -> float:
    """Two-sided Wilcoxon signed-rank p by enumerating every sign flip; ``paired.wilcoxon_p``'s p, faster.

    Zeros are dropped; tied magnitudes get midranks; the p is twice the smaller tail of the rank sum of
    the positive pairs, capped at 1 (what scipy's exact and full-permutation tests give up to 13 pairs).
    Above 13 pairs it calls ``paired.wilcoxon_p``. NaN without a nonzero value.
    """
    d = np.asarray(values, dtype=np.float64)
    d = d[d != 0]
    if d.size == 0:
        return float("nan")
    if d.size > _ENUMERATED:
        return wilcoxon_p(d)[0]
    ranks = stats.rankdata(np.abs(d))
    sums = _sign_patterns(d.size) @ ranks
    observed = float(ranks[d > 0].sum())
    tol = 1e-9 * max(1.0, float(ranks.sum()))
    tail = min(np.mean(sums >= observed - tol), np.mean(sums <= observed + tol))
    return float(min(1.0, 2.0 * tail))


def censored_lognormal_fit(groups: Mapping[str, Sequence[Time]]) -> tuple[dict[str, float], float]:
    """({group: mu}, sd): log time normal with a mean per group and one sd, by maximum likelihood.

    A censored time enters as ``log t >= log value``. The sd is shared (an accelerated-failure-time model:
    arms shift the log time, they do not change its spread), so a group with one observed time still gets
    a mean; fitting the reference alone at one observed time gave an sd of 0.05 and a median just past the
    budget. A group without an observed time gets mu NaN and stays out of the fit (its likelihood grows
    without bound as mu does). Every mu and the sd are NaN unless some group has two distinct observed
    values: where each group's observed times are one value each, the likelihood grows without bound as
    the sd shrinks to 0 (Nelder-Mead walked it to 0, where scipy divides 0 by 0).
    """
    logs = {g: (np.log(np.array([t.value for t in ts], dtype=np.float64)),
                np.array([t.censored for t in ts], dtype=bool)) for g, ts in groups.items()}
    fitted = [g for g, (_, c) in logs.items() if (~c).any()]
    if not any(np.unique(x[~c]).size >= 2 for x, c in logs.values()):
        return {g: float("nan") for g in groups}, float("nan")

    def nll(theta: np.ndarray) -> float:
        sd = math.exp(theta[-1])
        total = 0.0
        for mu, g in zip(theta[:-1], fitted, strict=True):
            x, c = logs[g]
            total += stats.norm.logpdf(x[~c], mu, sd).sum() + stats.norm.logsf(x[c], mu, sd).sum()
        return -float(total)

    seen = np.concatenate([logs[g][0][~logs[g][1]] for g in fitted])
    start = np.array([*(float(np.mean(logs[g][0])) for g in fitted), math.log(float(np.std(seen)))])
    fit = optimize.minimize(nll, start, method="Nelder-Mead",
                            options={"xatol": 1e-7, "fatol": 1e-10, "maxiter": 20_000, "maxfev": 20_000})
    mus = dict(zip(fitted, (float(v) for v in fit.x[:-1]), strict=True))
    return {g: mus.get(g, float("nan")) for g in groups}, float(math.exp(fit.x[-1]))


def _declared_faster(log: np.ndarray, arm_censored: np.ndarray, threshold: float) -> bool:
    """``ladder.verdict``'s "arm faster" on one simulated set of pairs, at a given p threshold."""
    median = float(np.median(log))
    moved = float(np.median(np.where(arm_censored, -np.inf, log)))
    return median > 0 and moved == median and signflip_p(log) < threshold


def design_power(mu: float, sd: float, ratio: float, pair_sd: float, pairs: int, budget: float,
                 grid: float = 1000.0, alpha: float = 0.05, holm_arms: int = 1, sims: int = 2000,
                 seed: int = 0) -> float:
    """The fraction of ``sims`` simulated studies where the declared rule says "arm faster" (module doc)."""
    if pairs < 1 or sims < 1 or not (sd > 0 and pair_sd >= 0 and ratio > 0 and budget > 0 and grid > 0):
        raise ValueError("design power needs pairs >= 1, sims >= 1, sd > 0, pair_sd >= 0, ratio > 0, "
                         "budget > 0 and grid > 0")
    rng = np.random.default_rng(seed)
    log_ref = rng.normal(mu, sd, (sims, pairs))
    log_arm = log_ref - math.log(ratio) + rng.normal(0.0, pair_sd, (sims, pairs))

    def observe(log_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.maximum(np.ceil(np.exp(log_t) / grid) * grid, grid)
        return np.minimum(t, budget), t > budget

    ref, ref_c = observe(log_ref)
    arm, arm_c = observe(log_arm)
    log = np.where(ref_c & arm_c, 0.0, np.log(ref / arm))
    threshold = alpha / holm_arms
    hits = sum(_declared_faster(log[i], arm_c[i] & ~ref_c[i], threshold) for i in range(sims))
    return hits / sims


def observed_pair_sd(by_arm: Mapping[str, Mapping[int, Time]]) -> tuple[float, int]:
    """(sd, pairs): the spread of exact log-ratios between every two arms, pooled over the arm pairs.

    Per two arms, the seeds where both times are observed give log(t_a / t_b); each such set is centred
    on its own mean (an arm pair's true ratio is not the spread) and the squared deviations are pooled,
    one degree of freedom lost per set. Sets under two pairs are left out; NaN with no degree of freedom.
    """
    squares, pairs, sets = 0.0, 0, 0
    for a, b in itertools.combinations(by_arm, 2):
        _, values, kinds = paired_log_ratios(by_arm[a], by_arm[b])
        logs = np.array([v for v, kind in zip(values, kinds, strict=True) if kind == "exact"])
        if logs.size < 2:
            continue
        squares += float(np.sum((logs - logs.mean()) ** 2))
        pairs, sets = pairs + logs.size, sets + 1
    return (math.sqrt(squares / (pairs - sets)) if pairs > sets else float("nan")), pairs


def design_power_rows(times: Mapping[str, Mapping[str, Mapping[int, Time]]], reference: str, budget: float,
                      holm_arms: int, pair_counts: Sequence[int], ratios: Sequence[float] = (2.0, 4.2),
                      pair_sds: Sequence[float] = PAIR_SDS, alpha: float = 0.05, sims: int = 2000,
                      seed: int = 0) -> pd.DataFrame:
    """A row per (metric, ratio, pair sd, pair count): the reference's fitted time and the design power.

    ``times``: metric -> arm -> seed -> that arm's time (every arm shares the fit's sd; seeds pair the
    arms for ``observed_pair_sd``). Power is NaN where the reference's mean is (no observed time).
    """
    rows = []
    for metric, by_arm in times.items():
        ref = list(by_arm.get(reference, {}).values())
        mus, sd = censored_lognormal_fit({arm: list(t.values()) for arm, t in by_arm.items()})
        mu = mus.get(reference, float("nan"))
        spread, spread_pairs = observed_pair_sd(by_arm)
        for ratio, pair_sd, pairs in itertools.product(ratios, pair_sds, dict.fromkeys(pair_counts)):
            power = design_power(mu, sd, ratio, pair_sd, pairs, budget, alpha=alpha, holm_arms=holm_arms,
                                 sims=sims, seed=seed) if math.isfinite(mu) and pairs >= 1 else float("nan")
            rows.append({"metric": metric, "ratio": ratio, "pair_sd": pair_sd, "pairs": pairs,
                         "holm_arms": holm_arms, "ref_runs": len(ref),
                         "ref_observed": sum(not t.censored for t in ref),
                         "ref_fit_median": math.exp(mu) if math.isfinite(mu) else float("nan"),
                         "ref_fit_sd": sd, "observed_pair_sd": spread, "observed_pairs": spread_pairs,
                         "power": power, "sims": sims})
    return pd.DataFrame(rows, columns=list(DESIGN_POWER_COLUMNS))


def design_power_markdown(table: pd.DataFrame, reference: str, budget: int) -> list[str]:
    """The design-power table as markdown: per primary metric, power at each pair count, Holm m, ratio, sd."""
    if table.empty:
        return []
    counts = list(dict.fromkeys(int(n) for n in table["pairs"]))
    sizes = sorted({int(m) for m in table["holm_arms"]})
    columns = [(m, n) for m in sizes for n in counts]
    step = (f"0.05 / {sizes[0]} (Holm over {sizes[0]} arms, the others null)" if len(sizes) == 1 else
            "0.05 / m (Holm over the m arms of the arm's declared family, `ladder.csv`'s holm_family, the "
            "others null)")
    lines = ["## Power of the declared verdict at this design (simulated)", "",
             "How often the declared rule would say \"arm faster\" if an arm were truly 2x or 4.2x faster "
             f"than `{reference}`. Log reach time is normal, a mean per arm and one sd for all, fitted to "
             f"the runs with censoring at the budget ({budget:,} env steps); a simulated arm's log time is "
             f"the same seed's `{reference}` time minus log(ratio) plus noise of sd `pair sd`; times are "
             "rounded up to the 1k evaluation grid and censored at the budget; the arm is declared faster "
             f"at Wilcoxon p under {step} with a median "
             "its bounds cannot move. An assumption, not a measurement: docs/study.md, \"Power of the "
             "declared verdict\".", "",
             "`observed pair sd`: the spread of log-ratios between arms that both reach the ring on a seed, "
             "pooled over every two arms (over that many pairs), to read the rows against.", "",
             "| metric | reference fit: median, shared sd of log (observed / runs) | "
             "observed pair sd (pairs) | ratio | pair sd | "
             + " | ".join(f"power at {n} pairs" + ("" if len(sizes) == 1 else f", m = {m}")
                          for m, n in columns) + " |",
             "|---|---|---|---|---|" + "---|" * len(columns)]
    for (metric, ratio, pair_sd), rows in table.groupby(["metric", "ratio", "pair_sd"], sort=False):
        first = rows.iloc[0]
        median = first["ref_fit_median"]
        fit = "n/a (no observed time)" if not math.isfinite(median) else (
            f"{median / 1000:.1f}k, {first['ref_fit_sd']:.2f}")
        cells = [rows.loc[(rows["holm_arms"] == m) & (rows["pairs"] == n), "power"] for m, n in columns]
        text = [("n/a" if c.empty or not math.isfinite(float(c.iloc[0])) else f"{float(c.iloc[0]):.2f}")
                for c in cells]
        spread = float(first["observed_pair_sd"])
        seen = f"{spread:.2f} ({first['observed_pairs']})" if math.isfinite(spread) else (
            f"n/a ({first['observed_pairs']})")
        lines.append(f"| {metric} | {fit} ({first['ref_observed']} / {first['ref_runs']}) | {seen} | "
                     f"{ratio:g}x | {pair_sd:g} | " + " | ".join(text) + " |")
    return [*lines, ""]


def ladder_design_power(per_run: pd.DataFrame, reference: str, budget: float, sims: int = MAX_SIMS,
                        seed: int = 0) -> pd.DataFrame:
    """``design_power_rows`` for the ladder's primary metrics, from ``ladder_runs`` rows.

    The pair counts are the most seeds any arm shares with ``reference`` and ``PAIR_COUNTS``. Holm's m is
    each declared family's size (``ladder.holm_families``), one set of rows per size present: with the
    Wilcoxon p's few values at 10 pairs, one more arm in the family moves the threshold across one of them
    (mech ladder, ring 2, 2x at pair sd 0.5, 10 pairs: 0.83 over 3 arms, 0.65 over 4), so each family's
    power is stated at its own m.
    """
    if per_run.empty or reference not in set(per_run["algo"]):
        return pd.DataFrame(columns=list(DESIGN_POWER_COLUMNS))
    arms = list(dict.fromkeys(per_run["algo"]))
    ref_seeds = set(per_run.loc[per_run["algo"] == reference, "seed"])
    shared = max((len(ref_seeds & set(per_run.loc[per_run["algo"] == a, "seed"])) for a in arms
                  if a != reference), default=0)
    if shared == 0:
        return pd.DataFrame(columns=list(DESIGN_POWER_COLUMNS))
    times = {m: {a: metric_times(per_run[per_run["algo"] == a], m) for a in arms} for m in PRIMARY_METRICS}
    counts = sorted({shared, *PAIR_COUNTS})
    sizes = sorted({len(counted) for _, counted in holm_families([a for a in arms if a != reference])})
    return pd.concat([design_power_rows(times, reference, budget, m, counts, sims=sims, seed=seed)
                      for m in sizes], ignore_index=True)
