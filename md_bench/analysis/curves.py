"""Learning curves as one tidy table `algo, task, seed, step, return`, from CSV or DreamerV3 scores files.

Every reader validates what it reads and raises `UserError` with one line naming the file, so a malformed
file never turns into a silently wrong table.
"""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from md_bench.analysis.labels import canonical_task
from md_bench.errors import UserError

__all__ = ["COLUMNS", "numeric_column", "read_scores_json", "read_tidy_csv", "seed_key", "validate_curves"]

COLUMNS: tuple[str, ...] = ("algo", "task", "seed", "step", "return")


def seed_key(seed: str) -> tuple[int, int | str]:
    """Sort key that puts seed "2" before seed "10"."""
    return (0, int(seed)) if seed.lstrip("-").isdigit() else (1, seed)


def numeric_column(df: pd.DataFrame, column: str, origin: str, line_offset: int = 2) -> pd.Series:
    """`df[column]` as floats; the first non-number or non-finite value is an error naming its line."""
    values = pd.to_numeric(df[column], errors="coerce")
    bad = values.isna() | ~np.isfinite(values.to_numpy(dtype=float, na_value=np.nan))
    if bad.any():
        first = int(np.flatnonzero(bad.to_numpy())[0])
        raw = df[column].iloc[first]
        got = "an empty value" if pd.isna(raw) else repr(raw) if isinstance(raw, str) else str(raw)
        raise UserError(
            f"{origin}: line {first + line_offset}: column '{column}' must be a finite number, got {got}"
        )
    return values.astype(float)


def validate_curves(df: pd.DataFrame, origin: str, line_offset: int = 2) -> pd.DataFrame:
    """Check columns, types and duplicates; return a clean copy sorted by algo, task, seed, step.

    `line_offset` maps a row index to the line a user sees in the file (2 for a CSV with a header).
    """
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise UserError(
            f"{origin}: missing column(s) {', '.join(missing)}; need {','.join(COLUMNS)} "
            f"(found {','.join(map(str, df.columns)) or 'none'})"
        )
    if df.empty:
        raise UserError(f"{origin}: no rows (only a header); nothing to analyse")
    out = pd.DataFrame(
        {
            "algo": df["algo"].astype(str).str.strip(),
            "task": df["task"].astype(str).str.strip().map(canonical_task),
            "seed": df["seed"].astype(str).str.strip(),
            "step": numeric_column(df, "step", origin, line_offset),
            "return": numeric_column(df, "return", origin, line_offset),
        }
    )
    for column in ("algo", "task", "seed"):
        empty = (out[column] == "") | df[column].isna().to_numpy()
        if empty.any():
            line = int(np.flatnonzero(empty.to_numpy())[0]) + line_offset
            raise UserError(f"{origin}: line {line}: column '{column}' is empty")
    dup = out.duplicated(["algo", "task", "seed", "step"], keep=False)
    if dup.any():
        rows = np.flatnonzero(dup.to_numpy())[:2]
        r = out.iloc[rows[0]]
        raise UserError(
            f"{origin}: duplicated step {r['step']:g} for algo={r['algo']} task={r['task']} seed={r['seed']} "
            f"(lines {rows[0] + line_offset} and {rows[1] + line_offset})"
        )
    return out.sort_values(["algo", "task", "seed", "step"], kind="stable").reset_index(drop=True)


def read_tidy_csv(path: Path) -> pd.DataFrame:
    """Read a long CSV with columns `algo,task,seed,step,return` (extra columns are ignored)."""
    try:
        df = pd.read_csv(path, dtype=str, keep_default_na=False, na_values=[""], skipinitialspace=True)
    except (pd.errors.ParserError, UnicodeDecodeError) as e:
        raise UserError(f"{path}: not a readable CSV file ({str(e).splitlines()[0]})") from None
    except pd.errors.EmptyDataError:
        raise UserError(f"{path}: empty file; need a header algo,task,seed,step,return") from None
    return validate_curves(df, str(path))


def read_scores_json(path: Path) -> pd.DataFrame:
    """Read the DreamerV3 scores format: a JSON (or gzipped JSON) list of `{task, method, seed, xs, ys}`."""
    try:
        opener = gzip.open if str(path).endswith(".gz") else open
        with opener(path, "rt", encoding="utf-8") as f:
            records = json.load(f)
    except (OSError, EOFError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UserError(f"{path}: not a readable JSON scores file ({str(e).splitlines()[0]})") from None
    if not isinstance(records, list) or not records:
        raise UserError(f"{path}: expected a non-empty JSON list of {{task, method, seed, xs, ys}} records")
    frames = []
    seen: dict[tuple[str, str, str], int] = {}
    for i, rec in enumerate(records):
        where = f"{path}: record {i}"
        if not isinstance(rec, dict):
            raise UserError(f"{where}: expected an object with keys task, method, seed, xs, ys")
        missing = [k for k in ("task", "method", "seed", "xs", "ys") if k not in rec]
        if missing:
            raise UserError(f"{where}: missing key(s) {', '.join(missing)}; need task, method, seed, xs, ys")
        xs, ys = rec["xs"], rec["ys"]
        if not isinstance(xs, list) or not isinstance(ys, list) or len(xs) != len(ys):
            raise UserError(f"{where}: xs and ys must be lists of the same length")
        if not xs:
            raise UserError(f"{where}: no points (empty xs)")
        for name in ("task", "method", "seed"):
            if not str(rec[name]).strip():
                raise UserError(f"{where}: {name} is empty")
        for name, values in (("xs", xs), ("ys", ys)):
            for j, v in enumerate(values):
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                    raise UserError(f"{where}: {name}[{j}] must be a finite number, got {json.dumps(v)}")
        key = (str(rec["method"]), canonical_task(str(rec["task"])), str(rec["seed"]))
        if key in seen:
            raise UserError(
                f"{path}: records {seen[key]} and {i} are both method={key[0]} task={key[1]} seed={key[2]}"
            )
        seen[key] = i
        steps = np.asarray(xs, dtype=float)
        if np.unique(steps).size < steps.size:
            values, counts = np.unique(steps, return_counts=True)
            raise UserError(f"{where}: duplicated step {values[counts > 1][0]:g} in xs")
        frames.append(
            pd.DataFrame(
                {
                    "algo": str(rec["method"]),
                    "task": str(rec["task"]),
                    "seed": str(rec["seed"]),
                    "step": steps,
                    "return": np.asarray(ys, dtype=float),
                }
            )
        )
    return validate_curves(pd.concat(frames, ignore_index=True), str(path))
