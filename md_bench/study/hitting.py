"""First hitting times of rings 2 and 3, censored at the budget, with bootstrap confidence intervals.

The paper's case study reports "nearly a 4.2x acceleration for first hitting time" of MD over DreamerV3
without saying how runs that never reach a ring count. Here a run that never reaches ring K within its
budget is *censored*: it counts as the budget (so medians and means that include one are lower bounds),
and every table says how many runs were censored.

The hitting time of a run is the env step of the first training step that ends in ring K, counted from the
start of the run (the random-action prefill included, evaluation episodes excluded): from an
``episodes.jsonl`` row, ``step - length + ringK_step`` (Three-Ring has action repeat 1).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
import pandas as pd

__all__ = [
    "HITTING_COLUMNS",
    "RATIO_COLUMNS",
    "RINGS",
    "SUMMARY_COLUMNS",
    "HittingTime",
    "bootstrap_ci",
    "first_hits",
    "hitting_frame",
    "ratio_table",
    "summary_table",
]

#: The rings whose first hitting time is measured (ring 1 is where every episode starts).
RINGS = (2, 3)
HITTING_COLUMNS = ("algo", "seed", "ring", "first_hit_step", "censored", "steps", "budget")
SUMMARY_COLUMNS = (
    "algo", "ring", "runs", "reached", "censored", "median", "median_ci_low", "median_ci_high", "mean",
    "mean_ci_low", "mean_ci_high", "budget",
)
RATIO_COLUMNS = (
    "numerator", "denominator", "ring", "ratio_of_medians", "median_ratio_ci_low", "median_ratio_ci_high",
    "ratio_of_means", "mean_ratio_ci_low", "mean_ratio_ci_high", "censored_numerator",
    "censored_denominator",
)


@dataclass(frozen=True)
class HittingTime:
    """The first hitting time of one ring in one run (or reference rollout)."""

    algo: str
    seed: int
    ring: int
    first_hit_step: int | None  # env step of the first hit; None if never within the budget
    budget: int  # env steps the run had

    @property
    def censored(self) -> bool:
        """Never reached within the budget."""
        return self.first_hit_step is None

    @property
    def steps(self) -> int:
        """The value the statistics use: the hitting step, or the budget for a censored run."""
        return self.budget if self.first_hit_step is None else self.first_hit_step


def first_hits(episodes: pd.DataFrame, rings: Iterable[int] = RINGS) -> dict[int, int | None]:
    """Env step of the first hit of each ring from ``episodes.jsonl`` rows (None: never reached).

    Rows need ``step`` (env step at the episode's end), ``length`` (env steps) and ``ring<K>_step`` (step
    within the episode of the first arrival in ring K, -1 if none).
    """
    out: dict[int, int | None] = {}
    for ring in rings:
        column = f"ring{ring}_step"
        if episodes.empty or column not in episodes:
            out[ring] = None
            continue
        within = episodes[column].to_numpy(dtype=np.int64)
        absolute = episodes["step"].to_numpy(dtype=np.int64) - episodes["length"].to_numpy(dtype=np.int64)
        hits = (absolute + within)[within >= 0]
        out[ring] = int(hits.min()) if hits.size else None
    return out


def hitting_frame(times: Iterable[HittingTime]) -> pd.DataFrame:
    """The rows of hitting_times.csv (``first_hit_step`` is empty where censored)."""
    rows = [
        {"algo": t.algo, "seed": t.seed, "ring": t.ring,
         "first_hit_step": pd.NA if t.censored else t.first_hit_step, "censored": t.censored,
         "steps": t.steps, "budget": t.budget}
        for t in times
    ]
    frame = pd.DataFrame(rows, columns=list(HITTING_COLUMNS))
    frame["first_hit_step"] = frame["first_hit_step"].astype("Int64")
    return frame


def bootstrap_ci(
    samples: list[np.ndarray], statistic: Callable[..., np.ndarray], n_boot: int, rng: np.random.Generator,
    level: float = 0.95,
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic(*samples)``, resampling each sample independently.

    ``statistic`` reduces the last axis: it gets arrays ``[n_boot, n_i]`` and returns ``[n_boot]``.
    """
    if n_boot < 1 or any(len(s) == 0 for s in samples):
        return (float("nan"), float("nan"))
    resampled = [s[rng.integers(0, len(s), (n_boot, len(s)))] for s in samples]
    values = np.asarray(statistic(*resampled), dtype=np.float64)
    tail = 100 * (1 - level) / 2
    low, high = np.percentile(values, [tail, 100 - tail])
    return float(low), float(high)


def _median(x: np.ndarray) -> np.ndarray:
    return np.median(x, axis=-1)


def _mean(x: np.ndarray) -> np.ndarray:
    return np.mean(x, axis=-1)


def _median_ratio(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return _median(x) / _median(y)


def _mean_ratio(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return _mean(x) / _mean(y)


def summary_table(hits: pd.DataFrame, n_boot: int = 10_000, seed: int = 0) -> pd.DataFrame:
    """Per (algo, ring): runs, reached, censored, median and mean with bootstrap 95% CIs (seeds resampled)."""
    rng = np.random.default_rng(seed)
    rows = []
    for (algo, ring), group in hits.groupby(["algo", "ring"], sort=False):
        steps = group["steps"].to_numpy(dtype=np.float64)
        censored = int(group["censored"].sum())
        med = bootstrap_ci([steps], _median, n_boot, rng)
        mean = bootstrap_ci([steps], _mean, n_boot, rng)
        rows.append({
            "algo": algo, "ring": int(ring), "runs": len(steps), "reached": len(steps) - censored,
            "censored": censored, "median": float(_median(steps)), "median_ci_low": med[0],
            "median_ci_high": med[1],
            "mean": float(_mean(steps)), "mean_ci_low": mean[0], "mean_ci_high": mean[1],
            "budget": int(group["budget"].max()),
        })
    return pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))


def ratio_table(
    hits: pd.DataFrame, numerator: str, denominators: Iterable[str], n_boot: int = 10_000, seed: int = 0
) -> pd.DataFrame:
    """``numerator``'s hitting time over each denominator's, per ring (> 1: the denominator is faster).

    The intervals resample the seeds of both algorithms independently (percentile bootstrap).
    """
    rng = np.random.default_rng(seed)
    rows = []
    for algo in denominators:
        for ring in RINGS:
            num = hits[(hits["algo"] == numerator) & (hits["ring"] == ring)]
            den = hits[(hits["algo"] == algo) & (hits["ring"] == ring)]
            if num.empty or den.empty:
                continue
            a, b = (g["steps"].to_numpy(dtype=np.float64) for g in (num, den))
            med = bootstrap_ci([a, b], _median_ratio, n_boot, rng)
            mean = bootstrap_ci([a, b], _mean_ratio, n_boot, rng)
            rows.append({
                "numerator": numerator, "denominator": algo, "ring": ring,
                "ratio_of_medians": float(_median_ratio(a, b)), "median_ratio_ci_low": med[0],
                "median_ratio_ci_high": med[1], "ratio_of_means": float(_mean_ratio(a, b)),
                "mean_ratio_ci_low": mean[0], "mean_ratio_ci_high": mean[1],
                "censored_numerator": int(num["censored"].sum()),
                "censored_denominator": int(den["censored"].sum()),
            })
    return pd.DataFrame(rows, columns=list(RATIO_COLUMNS))
