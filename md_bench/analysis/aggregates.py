"""Aggregates across tasks on normalised final scores, with rliable (Agarwal et al., 2021).

rliable's data contract: per method a matrix of final scores, runs x tasks. Scores are normalised per task,
by default by the reference method's maximum return (the same M_task as the threshold tables), or min-max by
a user table `task,min,max`. rliable needs the same number of runs on every task of a method, so a method
with uneven seed counts keeps its first n seeds on every task (n = its smallest count), and only tasks every
method has are used; the notes say what was dropped. Every bootstrap is seeded (see `_seeded`).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pandas as pd

from md_bench.analysis.curves import seed_key
from md_bench.analysis.labels import NAMES, Names, canonical_task, order_methods, order_tasks
from md_bench.analysis.stats import final_returns
from md_bench.errors import UserError

__all__ = [
    "METRICS",
    "aggregate_metrics",
    "improvement_pairs",
    "interval_estimates",
    "performance_profiles",
    "probability_of_improvement",
    "read_norm_table",
    "score_matrices",
]

METRICS: tuple[str, ...] = ("Median", "IQM", "Mean", "Optimality Gap")


def read_norm_table(path: Path) -> dict[str, tuple[float, float]]:
    """Min-max normalisation table: CSV `task,min,max`, one row per task."""
    try:
        df = pd.read_csv(path, dtype=str, keep_default_na=False)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
        raise UserError(
            f"{path}: not a readable CSV normalisation table ({str(e).splitlines()[0]})"
        ) from None
    missing = [c for c in ("task", "min", "max") if c not in df.columns]
    if missing:
        raise UserError(f"{path}: missing column(s) {', '.join(missing)}; need task,min,max")
    out = {}
    for i, row in df.iterrows():
        try:
            lo, hi = float(row["min"]), float(row["max"])
        except ValueError:
            raise UserError(f"{path}: line {i + 2}: min and max must be numbers") from None
        if not hi > lo:
            raise UserError(f"{path}: line {i + 2}: max must be greater than min for task {row['task']}")
        out[canonical_task(row["task"].strip())] = (lo, hi)
    return out


def score_matrices(
    curves: pd.DataFrame,
    final_window: float,
    ref_max: dict[str, float] | None = None,
    minmax: dict[str, tuple[float, float]] | None = None,
    names: Names = NAMES,
) -> tuple[dict[str, np.ndarray], list[str], list[str]]:
    """Normalised final scores per method (runs x tasks), the tasks used, and notes on what was dropped."""
    if minmax is None and ref_max is None:
        raise UserError("normalisation needs the reference method's maxima or a --norm-table")
    if minmax is not None:
        scale = dict(minmax)
    else:  # score / M_task; a task whose maximum is not positive cannot be normalised this way
        scale = {t: (0.0, m) for t, m in (ref_max or {}).items() if m > 0}
    methods = order_methods(curves["algo"].unique())
    have = curves.groupby("algo")["task"].agg(lambda s: set(s))
    tasks = [
        t for t in order_tasks(curves["task"].unique()) if t in scale and all(t in have[m] for m in methods)
    ]
    notes = []
    dropped = sorted(set(curves["task"]) - set(tasks))
    if dropped:
        notes.append(f"Aggregates leave out tasks that lack a normaliser or a method: {', '.join(dropped)}.")
    if not tasks:
        raise UserError("no task has every method and a normaliser; nothing to aggregate")
    finals = {
        (str(a), str(t)): final_returns(g, final_window) for (a, t), g in curves.groupby(["algo", "task"])
    }
    matrices = {}
    for m in methods:
        n = min(len(finals[(m, t)]) for t in tasks)
        cols, trimmed = [], []
        for t in tasks:
            seeds = sorted(finals[(m, t)].index, key=seed_key)
            trimmed += [f"{t} ({len(seeds)})"] if len(seeds) > n else []
            lo, hi = scale[t]
            cols.append((finals[(m, t)].loc[seeds[:n]].to_numpy() - lo) / (hi - lo))
        if trimmed:
            notes.append(
                f"{names(m)}: rliable needs the same number of runs on every task, so the first {n} seeds "
                f"(by seed number) are used on {', '.join(trimmed)}"
            )
        matrices[m] = np.stack(cols, axis=1)
    return matrices, tasks, notes


@contextmanager
def _seeded(seed: int) -> Iterator[None]:
    """Seed NumPy's global generator for one bootstrap, then put the caller's state back.

    rliable 1.2.0 draws its resampling indices with `np.random.choice` (the global generator) and ignores
    the `random_state` it accepts, so this is what makes the confidence intervals reproducible.
    """
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def aggregate_metrics(scores: np.ndarray) -> np.ndarray:
    """Median, IQM, mean and optimality gap (gamma = 1) of a runs x tasks matrix, in METRICS order."""
    from rliable import metrics

    return np.array(
        [
            metrics.aggregate_median(scores),
            metrics.aggregate_iqm(scores),
            metrics.aggregate_mean(scores),
            metrics.aggregate_optimality_gap(scores),
        ]
    )


def interval_estimates(
    matrices: dict[str, np.ndarray], reps: int, seed: int = 0, confidence: float = 0.95
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Point estimates [4] and stratified-bootstrap CIs [2, 4] of METRICS per method."""
    from rliable import library

    with _seeded(seed):
        return library.get_interval_estimates(
            matrices, aggregate_metrics, reps=reps, confidence_interval_size=confidence
        )


def performance_profiles(
    matrices: dict[str, np.ndarray], taus: np.ndarray, reps: int, seed: int = 0
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Score distributions (fraction of runs x tasks with normalised score > tau) and their CIs."""
    from rliable import library

    with _seeded(seed):
        return library.create_performance_profile(matrices, taus, reps=reps)


def improvement_pairs(methods: list[str], md_prefix: str = "md") -> list[tuple[str, str]]:
    """(MD variant, baseline) for every MD variant and every other method."""
    md = [m for m in methods if m.startswith(md_prefix)]
    return [(x, y) for x in md for y in methods if not y.startswith(md_prefix)]


def probability_of_improvement(
    matrices: dict[str, np.ndarray], pairs: list[tuple[str, str]], reps: int, seed: int = 0
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """P(X > Y) averaged over tasks for each pair `X,Y`, with stratified independent bootstrap CIs."""
    from rliable import library, metrics

    data = {f"{x},{y}": [matrices[x], matrices[y]] for x, y in pairs}
    with _seeded(seed):
        return library.get_interval_estimates(data, metrics.probability_of_improvement, reps=reps)
