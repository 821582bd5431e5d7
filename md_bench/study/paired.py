"""Paired statistics of two arms over seeds that share env starts, with censored times kept as bounds.

Seed k of one arm and seed k of the other see the same env starts, prefill actions and torch seed, so their
times are correlated (issue 25 measured about 0.81 on log post-prefill times): comparing arms seed by seed
removes that shared luck, where treating the seeds as independent samples does not.

A *censored* time (the run never got there within its budget) is a lower bound: the true time is at or past
its value. Every statistic here keeps track of what such a bound can do to it:

- the per-seed log-ratio ``log(t_ref / t_arm)`` (> 0: the arm is faster) is exact when both times are,
  a lower bound when only the reference is censored, an upper bound when only the arm is;
- a pair where *both* are censored is a tie at the budget: its log-ratio is 0 by convention (neither
  arm got there; their times beyond the budget are unknown), and it counts as exact. In restricted time
  (below), censored at the horizon, this is no convention: both are the horizon;
- an estimate (the median ratio, a CI end, a mean difference) is computed from the pairs' values with the
  bounds taken as values, then again with every lower-bounded pair moved to +inf and again with every
  upper-bounded pair moved to -inf (for restricted times: to the horizon, the farthest they can go). It
  is marked ``>=`` when only the first move changes it, ``<=`` when only the second does, ``?`` (not
  determined, either way) when both do, and is exact when neither does. The statistics are monotone in
  each pair's value, so these moves give the full range the censored pairs allow.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = [
    "MARKS",
    "Bounded",
    "Estimate",
    "PairedResult",
    "Time",
    "compare",
    "format_estimate",
    "format_p",
    "format_ratio",
    "format_steps",
    "holm_adjust",
    "kaplan_meier",
    "km_median",
    "paired_cells",
    "paired_log_ratios",
    "rmst",
    "wilcoxon_p",
]

#: How a bounded value is printed: exact, a lower bound (truth >= value), an upper bound, either way.
MARKS = {"exact": "", "lower": "≥", "upper": "≤", "both": "?"}


@dataclass(frozen=True)
class Time:
    """A time to an event (env steps); ``censored``: never seen within the budget, ``value`` a lower bound."""

    value: float
    censored: bool = False


@dataclass(frozen=True)
class Bounded:
    """A value and what censoring allows of it: ``side`` is exact, lower (truth >= value), upper or both."""

    value: float
    side: str = "exact"

    @property
    def mark(self) -> str:
        """``≥``, ``≤``, ``?`` or nothing."""
        return MARKS[self.side]


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its percentile-bootstrap interval, each end bounded on its own."""

    value: Bounded
    low: Bounded
    high: Bounded


@dataclass(frozen=True)
class PairedResult:
    """An arm against the reference, seed by seed (see the module docstring for the bounds)."""

    seeds: tuple[int, ...]  # the paired seeds, in order
    unpaired: tuple[int, ...]  # seeds that only one arm has (left out of every statistic)
    log_ratios: tuple[float, ...]  # log(t_ref / t_arm) per paired seed; bounds where censored
    kinds: tuple[str, ...]  # per pair: exact, ref_censored (lower bound), arm_censored (upper), both_censored
    censored_ref: int  # paired seeds whose reference time is censored (both_censored included)
    censored_arm: int
    censored_both: int
    median_ratio: Estimate  # exp(median of log-ratios); > 1: the arm is faster
    wilcoxon_p: float  # two-sided; NaN when every pair is a tie
    wilcoxon_method: str  # exact | permutation | asymptotic | none
    wilcoxon_pairs: int  # pairs with a nonzero log-ratio (the ones the test uses)
    horizon: float  # the restriction time of the restricted means
    rmst_ref: float  # Kaplan-Meier restricted mean time up to the horizon
    rmst_arm: float
    km_median_ref: Bounded  # Kaplan-Meier median; a lower bound when the curve never falls to 0.5
    km_median_arm: Bounded
    rmst_difference: Estimate  # mean over pairs of min(t_ref, h) - min(t_arm, h); > 0: the arm is faster
    n_boot: int
    level: float


def _side(point: float, at_low: float, at_high: float) -> str:
    """Which way the censored pairs can move an estimate (see the module docstring)."""
    up, down = at_high != point, at_low != point
    return "both" if up and down else "lower" if up else "upper" if down else "exact"


def _finite(lo: np.ndarray, point: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``lo`` and ``hi`` with infinities replaced by values past every finite one (same order, same ranks)."""
    finite = np.concatenate([point, lo[np.isfinite(lo)], hi[np.isfinite(hi)]])
    big = float(np.max(np.abs(finite))) + 1.0 if finite.size else 1.0
    return np.where(np.isneginf(lo), -big, lo), np.where(np.isposinf(hi), big, hi)


def _estimate(
    point: np.ndarray, lo: np.ndarray, hi: np.ndarray, statistic: Callable[[np.ndarray], np.ndarray],
    n_boot: int, rng: np.random.Generator, level: float,
) -> Estimate:
    """``statistic`` of the pairs and its percentile-bootstrap interval, resampling whole pairs.

    ``statistic`` reduces the last axis. The same resampled indices serve the three versions (values,
    lower-bounded pairs at their highest, upper-bounded at their lowest), so the marks compare like with like.
    """
    nan = Bounded(float("nan"))
    if point.size == 0:
        return Estimate(nan, nan, nan)
    lo, hi = _finite(lo, point, hi)
    versions = (point, lo, hi)
    value = Bounded(float(statistic(point)), _side(*(float(statistic(v)) for v in versions)))
    if n_boot < 1:
        return Estimate(value, nan, nan)
    index = rng.integers(0, point.size, (n_boot, point.size))
    tail = 100 * (1 - level) / 2
    ends = [np.percentile(statistic(v[index]), [tail, 100 - tail]) for v in versions]
    low, high = (Bounded(float(ends[0][i]), _side(ends[0][i], ends[1][i], ends[2][i])) for i in (0, 1))
    return Estimate(value, low, high)


def _exp(b: Bounded) -> Bounded:
    return Bounded(math.exp(b.value) if math.isfinite(b.value) else b.value, b.side)


def _median(x: np.ndarray) -> np.ndarray:
    return np.median(x, axis=-1)


def _mean(x: np.ndarray) -> np.ndarray:
    return np.mean(x, axis=-1)


def wilcoxon_p(values: np.ndarray) -> tuple[float, str, int]:
    """Two-sided Wilcoxon signed-rank p of ``values`` (per-pair differences), with the method and pairs used.

    Zeros (ties, both-censored pairs among them) are dropped first, as ``zero_method="wilcox"`` does; the
    bounds of singly censored pairs enter at their values. Then, explicitly rather than through scipy's
    version-dependent ``"auto"``: the exact null distribution without tied magnitudes and up to 50 pairs;
    with tied magnitudes, every one of the 2^n sign flips (``PermutationMethod``) up to 13 pairs; beyond that
    the normal approximation with scipy's tie correction and no continuity correction.
    """
    d = np.asarray(values, dtype=np.float64)
    d = d[d != 0]
    n = int(d.size)
    if n == 0:
        return float("nan"), "none", 0
    ties = np.unique(np.abs(d)).size < n
    if not ties and n <= 50:
        method: object = "exact"
        name = "exact"
    elif n <= 13:
        method, name = stats.PermutationMethod(n_resamples=2**n), "permutation"
    else:
        method = name = "asymptotic"
    result = stats.wilcoxon(d, zero_method="wilcox", alternative="two-sided", method=method)
    return float(result.pvalue), name, n


def holm_adjust(pvalues: np.ndarray) -> np.ndarray:
    """Holm's step-down adjusted p-values (family-wise error), in the input's order; NaN counts as 1.

    A NaN p (every pair tied: no evidence either way) enters the family as 1, so it never makes another
    arm's adjusted p smaller than it would be without it.
    """
    p = np.nan_to_num(np.asarray(pvalues, dtype=np.float64), nan=1.0)
    m = p.size
    order = np.argsort(p, kind="stable")
    adjusted = np.maximum.accumulate(np.minimum(1.0, (m - np.arange(m)) * p[order]))
    out = np.empty(m)
    out[order] = adjusted
    return out


def kaplan_meier(times: np.ndarray, censored: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Kaplan-Meier curve: event times and S just after each (a time censored at t is at risk at t)."""
    times = np.asarray(times, dtype=np.float64)
    censored = np.asarray(censored, dtype=bool)
    events = np.unique(times[~censored])
    at_risk = np.array([(times >= t).sum() for t in events])
    died = np.array([((times == t) & ~censored).sum() for t in events])
    return events, np.cumprod(1.0 - died / np.maximum(at_risk, 1)) if events.size else np.ones(0)


def km_median(times: np.ndarray, censored: np.ndarray) -> Bounded:
    """The first time the Kaplan-Meier curve is <= 0.5; if it never is, the largest time, as a lower bound."""
    times = np.asarray(times, dtype=np.float64)
    if times.size == 0:
        return Bounded(float("nan"))
    events, surv = kaplan_meier(times, censored)
    below = np.nonzero(surv <= 0.5)[0]
    return Bounded(float(events[below[0]])) if below.size else Bounded(float(times.max()), "lower")


def rmst(times: np.ndarray, censored: np.ndarray, horizon: float) -> float:
    """Restricted mean time: the area under the Kaplan-Meier curve from 0 to ``horizon``.

    With every censoring at or past the horizon this is the mean of ``min(t, horizon)``, exactly.
    """
    times = np.asarray(times, dtype=np.float64)
    if times.size == 0:
        return float("nan")
    events, surv = kaplan_meier(times, censored)
    keep = events < horizon
    edges = np.concatenate([[0.0], events[keep], [horizon]])
    levels = np.concatenate([[1.0], surv[keep]])
    return float(np.sum(levels * np.diff(edges)))


def _pairs(ref: Mapping[int, Time], arm: Mapping[int, Time], horizon: float) -> dict[str, np.ndarray]:
    """Per paired seed: the log-ratio and the restricted-time difference, each with its possible range."""
    seeds = sorted(set(ref) & set(arm))
    r = np.array([ref[s].value for s in seeds], dtype=np.float64)
    a = np.array([arm[s].value for s in seeds], dtype=np.float64)
    rc = np.array([ref[s].censored for s in seeds], dtype=bool)
    ac = np.array([arm[s].censored for s in seeds], dtype=bool)
    if np.any(r <= 0) or np.any(a <= 0) or not np.all(np.isfinite(np.concatenate([r, a]))):
        raise ValueError("paired times must be positive and finite (a log-ratio needs them)")
    both = rc & ac
    log = np.where(both, 0.0, np.log(r / a))
    inf = np.full(log.shape, np.inf)
    log_lo = np.where(ac & ~both, -inf, log)
    log_hi = np.where(rc & ~both, inf, log)
    # restricted times: a censored t is somewhere in [min(t, h), h]
    rr, ra = np.minimum(r, horizon), np.minimum(a, horizon)
    diff = rr - ra
    diff_lo = diff - np.where(ac, horizon - ra, 0.0)
    diff_hi = diff + np.where(rc, horizon - rr, 0.0)
    kinds = np.where(both, "both_censored",
                     np.where(rc, "ref_censored", np.where(ac, "arm_censored", "exact")))
    return {"seeds": np.array(seeds, dtype=np.int64), "ref": r, "arm": a, "ref_censored": rc,
            "arm_censored": ac, "both": both, "log": log, "log_lo": log_lo, "log_hi": log_hi, "diff": diff,
            "diff_lo": diff_lo, "diff_hi": diff_hi, "kinds": kinds}


def paired_log_ratios(
    ref: Mapping[int, Time], arm: Mapping[int, Time]
) -> tuple[tuple[int, ...], tuple[float, ...], tuple[str, ...]]:
    """(seeds, log-ratios, kinds) of the pairs, exactly as ``compare`` takes them, for figures."""
    p = _pairs(ref, arm, 1.0)  # the horizon only restricts times, which are not returned here
    return (tuple(int(s) for s in p["seeds"]), tuple(float(v) for v in p["log"]),
            tuple(str(k) for k in p["kinds"]))


def compare(
    ref: Mapping[int, Time], arm: Mapping[int, Time], horizon: float, n_boot: int = 10_000, seed: int = 0,
    level: float = 0.95,
) -> PairedResult:
    """``arm`` against ``ref`` over the seeds both have (seed -> time), restricted means up to ``horizon``.

    The bootstrap resamples seeds with replacement and keeps each seed's two times together (``n_boot``
    resamples from ``numpy.random.default_rng(seed)``, so intervals reproduce).
    """
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    if not horizon > 0:
        raise ValueError(f"horizon must be positive, got {horizon!r}")
    p = _pairs(ref, arm, horizon)
    rng = np.random.default_rng(seed)
    med = _estimate(p["log"], p["log_lo"], p["log_hi"], _median, n_boot, rng, level)
    diff = _estimate(p["diff"], p["diff_lo"], p["diff_hi"], _mean, n_boot, rng, level)
    pvalue, method, used = wilcoxon_p(p["log"])
    return PairedResult(
        seeds=tuple(int(s) for s in p["seeds"]),
        unpaired=tuple(sorted(set(ref) ^ set(arm))),
        log_ratios=tuple(float(v) for v in p["log"]),
        kinds=tuple(str(k) for k in p["kinds"]),
        censored_ref=int(p["ref_censored"].sum()), censored_arm=int(p["arm_censored"].sum()),
        censored_both=int(p["both"].sum()),
        median_ratio=Estimate(_exp(med.value), _exp(med.low), _exp(med.high)),
        wilcoxon_p=pvalue, wilcoxon_method=method, wilcoxon_pairs=used, horizon=float(horizon),
        rmst_ref=rmst(p["ref"], p["ref_censored"], horizon),
        rmst_arm=rmst(p["arm"], p["arm_censored"], horizon),
        km_median_ref=km_median(p["ref"], p["ref_censored"]),
        km_median_arm=km_median(p["arm"], p["arm_censored"]),
        rmst_difference=diff, n_boot=int(n_boot), level=float(level),
    )


# --- table cells ---------------------------------------------------------------------------------------


def _mark(b: Bounded, text: str) -> str:
    return f"{b.mark} {text}" if b.mark else text


def format_ratio(b: Bounded, digits: int = 2) -> str:
    """``"≥ 2.10x"``; ``"n/a"`` for NaN."""
    return "n/a" if not math.isfinite(b.value) else _mark(b, f"{b.value:.{digits}f}x")


def format_steps(b: Bounded, thousands: bool = True) -> str:
    """Env steps with the bound's mark: ``"15k"`` for whole thousands (``thousands``), else ``"3,092"``."""
    if not math.isfinite(b.value):
        return "n/a"
    v = b.value
    short = thousands and v != 0 and v == round(v) and round(v) % 1000 == 0
    return _mark(b, f"{round(v) // 1000}k" if short else f"{v:,.0f}")


def format_estimate(e: Estimate, cell: Callable[[Bounded], str] = format_ratio) -> str:
    """``"≥ 2.10x [1.30x, ≥ 3.00x]"``: the estimate and its interval, every bound marked."""
    if not math.isfinite(e.low.value):
        return cell(e.value)
    return f"{cell(e.value)} [{cell(e.low)}, {cell(e.high)}]"


def format_p(p: float) -> str:
    """``"0.031"``, ``"< 0.001"``, or ``"n/a"`` (no untied pair)."""
    return "n/a" if not math.isfinite(p) else "< 0.001" if p < 0.001 else f"{p:.3f}"


def _long(b: Bounded) -> str:
    return format_steps(b, thousands=False)


def paired_cells(result: PairedResult) -> dict[str, str]:
    """The cells of one row of a ladder table: pairs, censoring, ratio with CI, p, restricted means."""
    return {
        "pairs": str(len(result.seeds)),
        "censored": f"ref {result.censored_ref}, arm {result.censored_arm} (both {result.censored_both})",
        "median_ratio": format_estimate(result.median_ratio),
        "wilcoxon_p": (f"{format_p(result.wilcoxon_p)} ({result.wilcoxon_method}, "
                       f"{result.wilcoxon_pairs} pairs)"),
        "km_median": f"ref {format_steps(result.km_median_ref)}, arm {format_steps(result.km_median_arm)}",
        "rmst": f"ref {_long(Bounded(result.rmst_ref))}, arm {_long(Bounded(result.rmst_arm))}",
        "rmst_difference": format_estimate(result.rmst_difference, _long),
    }
