"""The guard table of Mind Dreamer runs (issue 26): are generated starts on the model's manifold.

Per run, from its metrics.jsonl (the median of the last ``WINDOW`` logged rows, as the run summary's guard
lines read them): the ratio of the cycle error of generated states to that of imagined states (per logged
row ``md/cycle_err_generated / md/cycle_err_imagined``, so runs logged before the ``guard/*`` metrics have
it too; the paper claims 1/43.5), Psi of generated states over Psi of the replay negatives
(``md/psi_generated / md/psi_replay``: > 1 means G found states the relays rate above the data), the cycle
KL and the RUF target's gap share; and the final evaluation return (eval.csv, mode policy). Per (algo,
task): the mean over seeds with a percentile bootstrap interval of the mean (``n_boot`` resamples).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from md_bench.analysis.labels import NAMES
from md_bench.analysis.rundirs import Run, find_run_dirs, read_run, read_run_curve
from md_bench.analysis.stats import key_rng, percentile_interval
from md_bench.logfiles import read_jsonl
from md_bench.training.guard_notes import PAPER_CYCLE_RATIO, WINDOW, number, recent_median

__all__ = ["GUARD_COLUMNS", "QUANTITIES", "guard_markdown", "guard_rows", "guard_summary"]

#: Per-run quantities: (column, how it is read), in table order.
QUANTITIES = {
    "cycle_err_ratio": "md/cycle_err_generated / md/cycle_err_imagined",
    "psi_ratio": "md/psi_generated / md/psi_replay",
    "cycle_kl": "md/cycle_kl",
    "ruf_gap_share": "guard/ruf_gap_share",
    "eval_return": "eval.csv, last row",
}
GUARD_COLUMNS = ("algo", "task", "seed", "env_steps", "rows", *QUANTITIES)


def _ratio(row: dict[str, Any], top: str, bottom: str) -> float:
    below = number(row, bottom)
    return number(row, top) / below if below and math.isfinite(below) else math.nan


def _last_eval(run: Run) -> float:
    """The return of the run's last evaluation (eval.csv, read as every analysis reads it: sorted by step)."""
    return float(read_run_curve(run, "eval")["return"].iloc[-1])


def guard_rows(roots: list[Path], tasks: list[str] | None = None) -> pd.DataFrame:
    """One row per finished run under ``roots`` that logged MD's cycle errors (GUARD_COLUMNS)."""
    out = []
    for root in roots:
        for run_dir in find_run_dirs(Path(root)):
            run = read_run(run_dir)
            if run.partial or (tasks and run.task not in tasks):
                continue
            logged = read_jsonl(run_dir / "metrics.jsonl", done=True)  # a done run: a torn row is refused
            rows = [r for r in logged if "md/cycle_err_generated" in r]
            if not rows:
                continue  # not a Mind Dreamer run
            out.append({
                "algo": run.algo, "task": run.task, "seed": int(run.seed), "env_steps": int(run.env_steps),
                "rows": min(len(rows), WINDOW),
                "cycle_err_ratio": recent_median(
                    _ratio(r, "md/cycle_err_generated", "md/cycle_err_imagined") for r in rows)[0],
                "psi_ratio": recent_median(_ratio(r, "md/psi_generated", "md/psi_replay") for r in rows)[0],
                "cycle_kl": recent_median(number(r, "md/cycle_kl") for r in rows)[0],
                "ruf_gap_share": recent_median(number(r, "guard/ruf_gap_share") for r in rows)[0],
                "eval_return": _last_eval(run),
            })
    frame = pd.DataFrame(out, columns=list(GUARD_COLUMNS))
    return frame.sort_values(["task", "algo", "seed"], kind="stable").reset_index(drop=True)


def guard_summary(rows: pd.DataFrame, n_boot: int = 2000, seed: int = 0,
                  confidence: float = 0.95) -> pd.DataFrame:
    """Per (task, algo): seeds, and per quantity the mean over seeds with its bootstrap interval."""
    out = []
    for (task, algo), group in rows.groupby(["task", "algo"], sort=False):
        row: dict[str, Any] = {"task": task, "algo": algo, "seeds": len(group)}
        for name in QUANTITIES:
            values = group[name].to_numpy(float)
            values = values[np.isfinite(values)]
            row[f"{name}_n"] = int(values.size)
            row[name] = float(values.mean()) if values.size else math.nan
            if values.size > 1 and n_boot > 0:
                idx = key_rng(seed, algo, task, name).integers(0, values.size, (n_boot, values.size))
                interval = percentile_interval(values[idx].mean(axis=1), confidence)
                row[f"{name}_low"], row[f"{name}_high"] = interval.low, interval.high
            else:
                row[f"{name}_low"] = row[f"{name}_high"] = math.nan
        out.append(row)
    return pd.DataFrame(out)


def _cell(row: pd.Series, name: str) -> str:
    mean, low, high = row[name], row[f"{name}_low"], row[f"{name}_high"]
    if not math.isfinite(mean):
        return "-"
    digits = ".1f" if name == "eval_return" else ".3g"
    interval = f" [{low:{digits}}, {high:{digits}}]" if math.isfinite(low) else ""
    return f"{mean:{digits}}{interval}"


def guard_markdown(summary: pd.DataFrame, rows: pd.DataFrame, n_boot: int) -> str:
    """The summary table, then the per-run values, with what each column is."""
    lines = ["| task | algo | seeds | cycle-error ratio, generated / imagined | Psi generated / replay | "
             "cycle KL | RUF gap share | final eval return |", "|---|---|---|---|---|---|---|---|"]
    for _, r in summary.iterrows():
        cells = " | ".join(_cell(r, name) for name in QUANTITIES)
        lines.append(f"| {r['task']} | {NAMES(r['algo'])} | {r['seeds']} | {cells} |")
    lines += ["", f"Mean over seeds [95% percentile bootstrap interval of the mean, {n_boot} resamples]; "
              f"each run's value is the median of its last {WINDOW} logged rows. Cycle-error ratio: "
              f"{QUANTITIES['cycle_err_ratio']} (the paper claims {PAPER_CYCLE_RATIO:.3f}, 43.5x lower; "
              "> 1: generated states are further off the model's manifold than imagined ones). Psi "
              f"generated / replay: {QUANTITIES['psi_ratio']}. RUF gap share: the share of the RUF "
              "target's variance the temporal gap j explains (logged by runs with guards only). Final "
              "eval return: the last evaluation of the mode policy (eval.csv). With fewer than 5 seeds an "
              "interval is the seeds' spread, not a 95% interval.", "",
              "| task | algo | seed | env steps | " + " | ".join(QUANTITIES) + " |",
              "|---|---|---|---|" + "---|" * len(QUANTITIES)]
    for _, r in rows.iterrows():
        cells = " | ".join("-" if not math.isfinite(r[n]) else f"{r[n]:.4g}" for n in QUANTITIES)
        lines.append(f"| {r['task']} | {r['algo']} | {r['seed']} | {r['env_steps']} | {cells} |")
    return "\n".join(lines) + "\n"
